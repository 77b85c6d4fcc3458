"""Camera -> model registration: the similarity, the neutral-pose fit and its checks, the hold, the registrar.

- :mod:`~handpin.registration.similarity`: ``Registration`` (``mMc``, its file) and ``umeyama``;
- :mod:`~handpin.registration.neutral_fit`: ``estimate_registration``, the fit of a neutral-pose hold;
- :mod:`~handpin.registration.neutral_check`: ``check_neutral_fit``, whether such a fit may be used;
- :mod:`~handpin.registration.hand_length`: ``fit_hand_length``, the model's size that fits the markers best;
- :mod:`~handpin.registration.hold`: ``NeutralHold``, the steady neutral pose a run starts from;
- :mod:`~handpin.registration.registrar`: ``NeutralRegistrar``, the tracker's registration from the hold.

The reasoning is in ``docs/tracking.md``.
"""
