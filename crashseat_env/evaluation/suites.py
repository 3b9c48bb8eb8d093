"""The named, versioned test suites and conditions a controller is scored on (``crashseat score``).

This module owns what is scored: the ``default`` grid (the three preset occupants x the four named pulses x
0 and 20 kg of equipment) and the ``held-out`` set (continuous occupants and triangle pulses inside the
training ranges, none of them a training-grid point), and the two conditions, ``nominal`` and ``robust``
(sensor noise and MR lag).  :data:`SUITE_VERSION` changes whenever a suite or a condition does, so that a
score can always say what it was measured on: :data:`SUITE_DIGESTS` holds the content digest of each version,
and :func:`suite_version` reports a suite whose contents match no version as ``unversioned-<digest>`` (a test
fails then, until the version is bumped and its digest recorded).
"""
from __future__ import annotations

from .evaluate import make_grid
from crashseat_env.physics.pulses import HELD_OUT_TRIANGLES

#: Bumped when any suite or condition below changes (scores of different versions are not comparable).
SUITE_VERSION = "1"
#: The content digest (:func:`suite_digest`) of each suite version.
SUITE_DIGESTS = {"1": "e5ace7346b4e6110070c85cbbf6f49080a6115a1f398742e08fd92856f81481f"}
HELD_OUT_OCCUPANTS = (50.0, 65.0, 85.0, 105.0)
HELD_OUT_EQUIPMENT = (0.0, 10.0)
#: The robustness condition: every observation with Gaussian noise of this standard deviation (scaled
#: units, see crashseat_env.tasks.task) and the MR yield force lagging its command by this time constant.
ROBUST_NOISE_STD = 0.01
ROBUST_MR_LAG_S = 0.01
CONDITIONS = {"nominal": {}, "robust": {"sensor_noise_std": ROBUST_NOISE_STD, "mr_lag_s": ROBUST_MR_LAG_S}}
SUITE_NAMES = ("default", "held-out")


def suite(name: str) -> list[dict]:
    """The scenarios of suite ``name`` (dicts of occupant, pulse and equipment_kg), in a fixed order."""
    if name == "default":
        return make_grid()
    if name == "held-out":
        return make_grid(HELD_OUT_OCCUPANTS, [n for n, _, _ in HELD_OUT_TRIANGLES], HELD_OUT_EQUIPMENT)
    raise ValueError(f"unknown suite {name!r}; valid: {', '.join(SUITE_NAMES)}")


def condition(name: str) -> dict:
    """The environment arguments of condition ``name`` (``nominal``: none; ``robust``: noise and lag)."""
    if name not in CONDITIONS:
        raise ValueError(f"unknown condition {name!r}; valid: {', '.join(CONDITIONS)}")
    return dict(CONDITIONS[name])


def contents() -> dict:
    """What the suites score, as plain data: every scenario of every suite, every condition, and the pulses'
    tables (a digest of each acceleration history)."""
    from crashseat_env.common.io import sha256_json
    from crashseat_env.physics.pulses import get_pulse

    grids = {name: [dict(s) for s in suite(name)] for name in SUITE_NAMES}
    pulses = {}
    for name in dict.fromkeys(s["pulse"] for g in grids.values() for s in g):
        p = get_pulse(name)
        pulses[name] = {"table_dt_s": float(p.table_dt_s).hex(),
                        "accel_sha256": sha256_json([float(a).hex() for a in p.accel_mps2])}
    return {"suites": grids, "conditions": {name: dict(kw) for name, kw in CONDITIONS.items()}, "pulses": pulses}


def suite_digest() -> str:
    """SHA-256 of :func:`contents` as canonical JSON."""
    from crashseat_env.common.io import sha256_json

    return sha256_json(contents())


def suite_version() -> str:
    """:data:`SUITE_VERSION` when the contents match its recorded digest, else ``unversioned-<digest[:12]>``."""
    digest = suite_digest()
    return SUITE_VERSION if SUITE_DIGESTS.get(SUITE_VERSION) == digest else f"unversioned-{digest[:12]}"


def describe() -> dict:
    """The suites and conditions as plain data (for JSON outputs)."""
    return {"suite_version": suite_version(), "suite_sha256": suite_digest(), **contents()}
