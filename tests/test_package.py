"""The package's public names: lazy, each from the module that defines it."""

import importlib
import subprocess
import sys

import handpin


def test_every_public_name_resolves_to_the_object_of_its_defining_module():
    assert sorted(handpin.__all__) == sorted(handpin._EXPORTS)
    for name, module_name in handpin._EXPORTS.items():
        value = getattr(handpin, name)
        assert value is getattr(importlib.import_module(module_name), name), name
        if hasattr(value, "__module__") and not isinstance(value, (tuple, dict)):
            assert value.__module__ == module_name, name  # the defining module, not a re-export
    assert set(handpin.__all__) <= set(dir(handpin))


def test_import_handpin_is_lazy():
    code = "import sys, handpin; print(sorted(m for m in ('cv2', 'pinocchio', 'meshcat') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
