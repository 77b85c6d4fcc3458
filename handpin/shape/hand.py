"""The geometry of one person's hand: where each digit starts on the palm and how long its bones are.

A :class:`HandShape` is what the model is built from (``handpin.load_hand(shape=...)``,
``xacro hand.urdf.xacro shape:=my_hand.yaml``). :meth:`HandShape.default` is the
published proportions (Buchholz et al. 1992) scaled by one hand length, the model every
hand had before shapes existed; a person's own shape comes from
:func:`handpin.fit_shape` or :func:`handpin.calibrate_shape`, and is kept in a small
YAML file (:meth:`HandShape.save`, :meth:`HandShape.load`). The file format and the
checks: ``docs/shape.md``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from handpin.exceptions import ModelError
from handpin.shape._fields import check_keys, checked_number, checked_triple, prefixed, yaml_float

if TYPE_CHECKING:
    from handpin.types import PathLike

FINGERS = ("index", "middle", "ring", "little")
DIGITS = ("thumb",) + FINGERS
SIDES = ("right", "left")
HAND_LENGTH_RANGE = (0.05, 0.40)  # [m] plausible adult and child hands, with margin

# The three segments of each digit, palm outward; the model's link names are f"{digit}_{segment}".
SEGMENTS = {"thumb": ("metacarpal", "proximal", "distal"), **{f: ("proximal", "middle", "distal") for f in FINGERS}}

# Buchholz, Armstrong & Goldstein, "Anthropometric data for describing the kinematics of the
# human hand", Ergonomics 35(3), 1992, as reproduced in models/hand.urdf.xacro (which keeps
# its own copy for rendering without a shape file): segment length / hand length, and the
# MP (thumb: CM) joint centre as (distal / hand length, radial / hand breadth).
BUCHHOLZ_LENGTHS = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.245, 0.143, 0.097),
    "middle": (0.266, 0.170, 0.108),
    "ring": (0.244, 0.165, 0.107),
    "little": (0.204, 0.117, 0.093),
}
BUCHHOLZ_BASES = {
    "thumb": (0.073, 0.196),
    "index": (0.447, 0.251),
    "middle": (0.446, 0.0),
    "ring": (0.409, -0.206),
    "little": (0.368, -0.402),
}
BREADTH_RATIO = 0.45  # hand breadth / hand length
FOREARM_RATIO = 1.3  # default forearm length / hand length
MARKER_OFFSET = 0.005  # [m] default skin surface to marker centre
# DIP ~ 2/3 PIP (Rijpkema & Girard 1991); people range over roughly 0.5-0.8.
DIP_PIP_RATIO = 2.0 / 3.0

# How far a shape may depart from the default of its hand length before it is called impossible
# (a misplaced or mis-scaled value rather than a person): every segment within these factors of its
# default, every base within this many hand lengths of its default, per coordinate. The factors
# also keep each bone longer than the rounded end of its skin.
LENGTH_FACTORS = (0.5, 2.0)
BASE_TOLERANCE = 0.15  # [hand lengths]
RATIO_RANGE = (0.0, 1.5)
FOREARM_RANGE = (0.0, 1.0)  # [m], lower bound excluded
MARKER_OFFSET_RANGE = (0.0, 0.05)  # [m]

_TOP_KEYS = ("side", "hand_length", "forearm_length", "marker_offset", "digits")
_DIGIT_KEYS = ("base", "lengths", "dip_pip_ratio")


@dataclass(frozen=True)
class DigitShape:
    """One digit: where it starts on the palm and its three segment lengths.

    Attributes:
        base: [m] the MP joint (thumb: CM joint) in the ``palm`` frame: x from the wrist
            toward the middle finger's MP joint, y toward the thumb of a right hand (a left
            hand's thumb side is -y: the values are the frame's, not mirrored), z out of the
            back of the hand.
        lengths: [m] fingers: proximal, middle, distal phalanx; thumb: metacarpal,
            proximal, distal phalanx (joint to joint, the distal one to the tip).
        dip_pip_ratio: fingers: DIP = ratio x PIP, the IK's coupling prior; thumb: IP / MP
            (not used by the IK, kept for symmetry).
    """

    base: tuple[float, float, float]
    lengths: tuple[float, float, float]
    dip_pip_ratio: float = DIP_PIP_RATIO

    def __post_init__(self) -> None:
        base = checked_triple(self.base, "base", "x, y, z in metres")
        lengths = checked_triple(self.lengths, "lengths", "metres")
        for i, length in enumerate(lengths):
            if not length > 0:
                raise ModelError(f"lengths[{i}] must be a positive number of metres, got {self.lengths[i]!r}")
        lo, hi = RATIO_RANGE
        ratio = checked_number(self.dip_pip_ratio, "dip_pip_ratio", f"a number between {lo} and {hi}")
        if not lo <= ratio <= hi:
            raise ModelError(f"dip_pip_ratio must be a number between {lo} and {hi}, got {self.dip_pip_ratio!r}")
        object.__setattr__(self, "base", base)
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "dip_pip_ratio", ratio)

    def mirrored(self) -> DigitShape:
        """The same digit on the other hand (``base`` y negated)."""
        x, y, z = self.base
        return DigitShape((x, -y, z), self.lengths, self.dip_pip_ratio)


class _Digits(Mapping[str, DigitShape]):
    """The five digits in ``DIGITS`` order: an immutable, hashable, picklable mapping."""

    __slots__ = ("_items",)

    def __init__(self, items: Mapping[str, DigitShape]) -> None:
        self._items = {d: items[d] for d in DIGITS}

    def __getitem__(self, key: str) -> DigitShape:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return hash(tuple(self._items.items()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self._items) == dict(other.items())

    def __repr__(self) -> str:
        return repr(self._items)

    def __getstate__(self) -> dict[str, DigitShape]:
        return self._items

    def __setstate__(self, state: dict[str, DigitShape]) -> None:
        self._items = state


@dataclass(frozen=True)
class HandShape:
    """The geometry of one hand, everything the model needs besides the joints.

    Attributes:
        side: ``"right"`` or ``"left"``.
        digits: :data:`DIGITS` -> :class:`DigitShape` (all five, in that order).
        forearm_length: [m] elbow centre to wrist centre.
        marker_offset: [m] skin surface to marker centre.
        hand_length: [m] the nominal size (wrist crease to middle fingertip of the default
            proportions). It scales what the shape does not list: the skin radii (so the
            markers' heights above the bones), the palm's outline, the wrist marker's place.

    Frozen and hashable (the model's URDF is cached per shape). Every value is checked on
    construction; a bad one is a :class:`~handpin.exceptions.ModelError` naming its field.
    """

    side: str
    digits: Mapping[str, DigitShape]
    forearm_length: float
    marker_offset: float
    hand_length: float

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ModelError(f"side must be one of {SIDES}, got {self.side!r}")
        lo, hi = HAND_LENGTH_RANGE
        length = checked_number(self.hand_length, "hand_length", f"a number of metres between {lo} and {hi}")
        if not lo <= length <= hi:
            hint = " (did you give millimetres?)" if length > hi else ""
            raise ModelError(
                f"hand_length must be a number of metres between {lo} and {hi}, got {self.hand_length!r}{hint}"
            )
        forearm = checked_number(self.forearm_length, "forearm_length", "a positive number of metres")
        if not FOREARM_RANGE[0] < forearm <= FOREARM_RANGE[1]:
            raise ModelError(
                f"forearm_length must be a number of metres in (0, {FOREARM_RANGE[1]}], got {self.forearm_length!r}"
            )
        lo, hi = MARKER_OFFSET_RANGE
        offset = checked_number(self.marker_offset, "marker_offset", f"a number of metres in [{lo}, {hi}]")
        if not lo <= offset <= hi:
            raise ModelError(f"marker_offset must be a number of metres in [{lo}, {hi}], got {self.marker_offset!r}")
        if not isinstance(self.digits, Mapping):
            raise ModelError(f"digits must be a mapping of {', '.join(DIGITS)} to DigitShape, got {self.digits!r}")
        for name in self.digits:
            if name not in DIGITS:
                raise ModelError(f"digits.{name} is not a digit (the digits are {', '.join(DIGITS)})")
        for name in DIGITS:
            if name not in self.digits:
                raise ModelError(f"digits.{name} is missing (the shape needs all of {', '.join(DIGITS)})")
            if not isinstance(self.digits[name], DigitShape):
                raise ModelError(f"digits.{name} must be a DigitShape, got {self.digits[name]!r}")
        object.__setattr__(self, "hand_length", length)
        object.__setattr__(self, "forearm_length", forearm)
        object.__setattr__(self, "marker_offset", offset)
        object.__setattr__(self, "digits", _Digits(self.digits))
        self._check_geometry()

    def _check_geometry(self) -> None:
        """Every segment and base near enough the default of this hand length to be a hand."""
        default = HandShape._default_digits(self.hand_length, self.side)
        lo, hi = LENGTH_FACTORS
        for name in DIGITS:
            digit, ref = self.digits[name], default[name]
            for i, (length, nominal) in enumerate(zip(digit.lengths, ref.lengths, strict=True)):
                if not lo * nominal <= length <= hi * nominal:
                    raise ModelError(
                        f"digits.{name}.lengths[{i}] ({name} {SEGMENTS[name][i]}) must be between {lo:g} and {hi:g} "
                        f"times its default {nominal:.4f} m for hand_length {self.hand_length:g} m, got {length!r}"
                    )
            tolerance = BASE_TOLERANCE * self.hand_length
            for i, (value, nominal) in enumerate(zip(digit.base, ref.base, strict=True)):
                if abs(value - nominal) > tolerance:
                    hint = ""
                    if i == 1 and abs(-value - nominal) <= tolerance:
                        hint = f" (a {SIDES[1 - SIDES.index(self.side)]} hand's value? side is {self.side})"
                    raise ModelError(
                        f"digits.{name}.base[{i}] must lie within the palm, at most {tolerance:.4f} m "
                        f"({BASE_TOLERANCE:g} hand lengths) from its default {nominal:.4f} m, got {value!r}{hint}"
                    )

    # -- construction ----------------------------------------------------------------

    @staticmethod
    def _default_digits(hand_length: float, side: str) -> dict[str, DigitShape]:
        """The default digits, computed with the same float operations as the xacro (so FK is identical)."""
        s = 1 if side == "right" else -1
        breadth = BREADTH_RATIO * hand_length
        digits = {}
        for name in DIGITS:
            x, y = BUCHHOLZ_BASES[name]
            base = (x * hand_length, s * y * breadth, 0.0)
            lengths = tuple(r * hand_length for r in BUCHHOLZ_LENGTHS[name])
            digits[name] = DigitShape(base, lengths, DIP_PIP_RATIO)  # type: ignore[arg-type]  # three lengths
        return digits

    @classmethod
    def default(
        cls,
        hand_length: float = 0.20,
        side: str = "right",
        *,
        forearm_length: float | None = None,
        marker_offset: float = MARKER_OFFSET,
    ) -> HandShape:
        """The published proportions scaled to ``hand_length`` [m]: the model of a hand given only its length.

        Args:
            hand_length: wrist crease to middle fingertip [m].
            side: ``"right"`` or ``"left"``.
            forearm_length: elbow to wrist centre [m]; None = 1.3 x hand_length.
            marker_offset: skin surface to marker centre [m].
        """
        if side not in SIDES:
            raise ModelError(f"side must be one of {SIDES}, got {side!r}")
        lo, hi = HAND_LENGTH_RANGE
        length = checked_number(hand_length, "hand_length", f"a number of metres between {lo} and {hi}")
        if not lo <= length <= hi:
            hint = " (did you give millimetres?)" if length > hi else ""
            raise ModelError(f"hand_length must be a number of metres between {lo} and {hi}, got {hand_length!r}{hint}")
        forearm = FOREARM_RATIO * length if forearm_length is None else forearm_length
        return cls(side, cls._default_digits(length, side), forearm, marker_offset, length)

    def replace(self, **changes: Any) -> HandShape:
        """A copy with some fields changed (``dataclasses.replace``; checked like a new shape)."""
        return dataclasses.replace(self, **changes)

    def with_digit(self, name: str, **changes: Any) -> HandShape:
        """A copy with one digit's fields changed, e.g. ``shape.with_digit("index", lengths=(...))``."""
        if name not in DIGITS:
            raise ModelError(f"{name!r} is not a digit (the digits are {', '.join(DIGITS)})")
        digits = dict(self.digits)
        try:
            digits[name] = dataclasses.replace(digits[name], **changes)
        except ModelError as exc:
            raise prefixed(f"digits.{name}.", exc) from None
        return self.replace(digits=digits)

    def mirrored(self) -> HandShape:
        """The same hand on the other side (the mirror image across the palm's x-z plane)."""
        other = SIDES[1 - SIDES.index(self.side)]
        return HandShape(
            other,
            {d: s.mirrored() for d, s in self.digits.items()},
            self.forearm_length,
            self.marker_offset,
            self.hand_length,
        )

    def is_default(self) -> bool:
        """Whether this is :meth:`default` of its hand length, side, forearm and marker offset."""
        return self == HandShape.default(
            self.hand_length, self.side, forearm_length=self.forearm_length, marker_offset=self.marker_offset
        )

    # -- reading out -----------------------------------------------------------------

    def segment_lengths(self) -> dict[str, float]:
        """Segment name -> length [m], e.g. ``"index_proximal"``, ``"thumb_metacarpal"`` (the model's link names)."""
        return {
            f"{d}_{seg}": length
            for d in DIGITS
            for seg, length in zip(SEGMENTS[d], self.digits[d].lengths, strict=True)
        }

    def dip_pip_ratios(self) -> dict[str, float]:
        """Finger -> its DIP / PIP coupling ratio (the four fingers; the thumb's IP / MP is not a DIP)."""
        return {f: self.digits[f].dip_pip_ratio for f in FINGERS}

    # -- the file --------------------------------------------------------------------

    def to_yaml(self) -> str:
        """The shape as the text :meth:`save` writes (plain YAML, lengths in metres, exact floats)."""
        lines = [
            "# handpin hand shape (handpin.HandShape): lengths in metres.",
            "# base: the digit's MP joint (thumb: CM joint) in the palm frame: x from the wrist toward the",
            "#   middle finger's MP joint, y toward the thumb of a right hand (-y for a left hand), z out of",
            "#   the back of the hand.",
            "# lengths: fingers proximal, middle, distal phalanx; thumb metacarpal, proximal, distal.",
            "# dip_pip_ratio: fingers DIP / PIP (the IK's coupling prior); thumb IP / MP.",
            "# Read by handpin.HandShape.load and by: xacro hand.urdf.xacro shape:=<this file>",
            f"side: {self.side}",
            f"hand_length: {yaml_float(self.hand_length)}",
            f"forearm_length: {yaml_float(self.forearm_length)}",
            f"marker_offset: {yaml_float(self.marker_offset)}",
            "digits:",
        ]
        for name in DIGITS:
            digit = self.digits[name]
            lines += [
                f"  {name}:",
                f"    base: [{', '.join(map(yaml_float, digit.base))}]",
                f"    lengths: [{', '.join(map(yaml_float, digit.lengths))}]",
                f"    dip_pip_ratio: {yaml_float(digit.dip_pip_ratio)}",
            ]
        return "\n".join(lines) + "\n"

    def save(self, path: PathLike) -> None:
        """Write the shape as a small YAML file (see :meth:`to_yaml`)."""
        target = Path(path)
        try:
            target.write_text(self.to_yaml())
        except OSError as exc:
            raise ModelError(f"cannot write {target}: {exc.strerror or exc}") from None

    @classmethod
    def from_dict(cls, raw: object) -> HandShape:
        """A shape from the mapping a YAML file holds (as :meth:`load` reads it); errors name the field."""
        if not isinstance(raw, Mapping):
            raise ModelError(f"expected a mapping of {', '.join(_TOP_KEYS)}, got {raw!r}")
        check_keys(raw, _TOP_KEYS, "", required=_TOP_KEYS)
        digits_raw = raw["digits"]
        if not isinstance(digits_raw, Mapping):
            raise ModelError(f"digits must be a mapping of {', '.join(DIGITS)}, got {digits_raw!r}")
        check_keys(digits_raw, DIGITS, "digits.", required=DIGITS)
        digits = {}
        for name in DIGITS:
            entry = digits_raw[name]
            if not isinstance(entry, Mapping):
                raise ModelError(f"digits.{name} must be a mapping of base, lengths (and dip_pip_ratio), got {entry!r}")
            check_keys(entry, _DIGIT_KEYS, f"digits.{name}.", required=("base", "lengths"))
            try:
                digits[name] = DigitShape(entry["base"], entry["lengths"], entry.get("dip_pip_ratio", DIP_PIP_RATIO))
            except ModelError as exc:
                raise prefixed(f"digits.{name}.", exc) from None
        return cls(raw["side"], digits, raw["forearm_length"], raw["marker_offset"], raw["hand_length"])

    @classmethod
    def load(cls, path: PathLike) -> HandShape:
        """Read a shape file written by :meth:`save` (or by hand); a bad value is a one-line error naming it."""
        import yaml  # type: ignore[import-untyped]  # PyYAML comes with xacro; no stubs installed

        source = Path(path)
        try:
            text = source.read_text()
        except OSError as exc:
            raise ModelError(f"cannot read the hand shape {source}: {exc.strerror or exc}") from None
        try:
            # SafeConstructor's own table: xacro adds its unit tags (!millimeters ...) to SafeLoader
            # when it first reads a file, and a file must not read differently after that.
            loader = yaml.SafeLoader(text)
            loader.yaml_constructors = yaml.constructor.SafeConstructor.yaml_constructors
            try:
                raw = loader.get_single_data()
            finally:
                loader.dispose()
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" (line {mark.line + 1})" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ModelError(f"{source}: not a valid YAML file{where}: {problem}") from None
        try:
            return cls.from_dict(raw)
        except ModelError as exc:
            raise prefixed(f"{source}: ", exc) from None


def as_shape(shape: HandShape | PathLike) -> HandShape:
    """A :class:`HandShape`, or one read from the YAML file at ``shape``."""
    if isinstance(shape, HandShape):
        return shape
    if isinstance(shape, (str, Path)) or hasattr(shape, "__fspath__"):
        return HandShape.load(shape)
    raise ModelError(f"shape must be a HandShape or the path of a hand shape YAML file, got {shape!r}")
