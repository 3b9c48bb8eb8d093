"""crashseat-env baselines: passive, skyhook (paper readings and tuned), soft landing, its feedback form, the
VLEA, the model-predictive controller (and its true-state diagnostic), the certainty-equivalent causal reference
(``mpc-ce``), constant-ideal, oracle.

Every controller implements :class:`crashseat_env.baselines.base.Policy`; :func:`get_policy`
turns a name (or a user callable) into one.  The folder is ``baselines/`` in
the repository and installs as ``crashseat_env.baselines``, so it never
shadows another distribution's top-level ``baselines``.
"""
from __future__ import annotations

from .base import CallablePolicy, Passive, Policy, ScenarioView, decode

#: skyhook-paper is eq. 3 as printed (d_seat = stroke, product form); the -text / -remaining variants
#: read d_seat otherwise, the -switched variants use the on-off skyhook form (see baselines/skyhook.py).
POLICY_NAMES = ("passive", "skyhook-paper", "skyhook-paper-text", "skyhook-paper-remaining",
                "skyhook-paper-switched", "skyhook-paper-text-switched", "skyhook-paper-remaining-switched",
                "skyhook-tuned", "soft-landing", "soft-landing-feedback", "vlea", "mpc", "mpc-true-state",
                "mpc-ce", "constant-ideal", "oracle")
#: The causal sensor-feedback laws of the field, each tuned by its command (baselines/feedback.py); the
#: yardsticks a learned controller is measured against beside the oracle bound.
SENSOR_FEEDBACK = ("skyhook-tuned", "soft-landing", "soft-landing-feedback", "vlea")
#: ``mpc`` (baselines/mpc.py) is a separate causal yardstick, not a sensor-feedback law; ``mpc-true-state`` is its
#: diagnostic twin that reads the body's true state (what the observer costs), never a causal yardstick.
#: ``mpc-ce`` (baselines/mpc_ce.py) identifies the crash from the sensors and plans with the oracle's optimiser:
#: the causal reference (it knows only the past), not a real-time controller.


def get_policy(spec) -> Policy:
    """A policy from a name in :data:`POLICY_NAMES`, a :class:`Policy`, or a callable ``f(obs) -> force_N``."""
    if isinstance(spec, Policy):
        return spec
    if callable(spec) and not isinstance(spec, str):
        return CallablePolicy(spec)
    if not isinstance(spec, str):
        raise ValueError(f"policy must be a name, a Policy or a callable, got {spec!r}")
    from . import skyhook

    if spec == "passive":
        return Passive()
    readings = {"skyhook-paper": ("printed", "stroke"), "skyhook-paper-text": ("printed", "text"),
                "skyhook-paper-remaining": ("printed", "remaining"), "skyhook-paper-switched": ("switched", "stroke"),
                "skyhook-paper-text-switched": ("switched", "text"),
                "skyhook-paper-remaining-switched": ("switched", "remaining")}
    if spec in readings:
        form, d_seat = readings[spec]
        policy = skyhook.skyhook_paper(form=form, d_seat=d_seat)
        policy.name = spec
        return policy
    if spec == "skyhook-tuned":
        return skyhook.skyhook_tuned()
    if spec in ("soft-landing", "soft-landing-feedback", "vlea"):
        from .feedback import tuned
        return tuned(spec)
    if spec in ("mpc", "mpc-true-state"):
        from .mpc import tuned as mpc_tuned
        return mpc_tuned(spec)
    if spec == "mpc-ce":
        from .mpc_ce import tuned as mpc_ce_tuned
        return mpc_ce_tuned()
    if spec == "constant-ideal":
        from .constant import ConstantIdeal
        return ConstantIdeal()
    if spec == "oracle":
        from .oracle import Oracle
        # a bar on a terminal, plain lines every few seconds on a pipe or a file (crashseat_env.common.progress)
        return Oracle(progress=True)
    raise ValueError(f"unknown policy {spec!r}; valid names: {', '.join(POLICY_NAMES)} (or 'pretrained', or a path to a .zip model)")


__all__ = ["Policy", "ScenarioView", "CallablePolicy", "Passive", "decode", "get_policy", "POLICY_NAMES",
           "SENSOR_FEEDBACK"]
