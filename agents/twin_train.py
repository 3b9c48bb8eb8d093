"""Training the crash controller by backpropagation through time through the torch twin (agents/twin.py).

This module owns the twin-trained recipe: the training pool (crashes drawn from the training ranges, never
the scored grids, each with its oracle bound as the per-crash normaliser, solved once and kept in a file),
the optional edge pool (more crashes of the same ranges, only where a constant command keeps the stroke
within its limit near the device limit: the feasibility edge, which a uniform draw barely samples),
the policy (the shipped PPO policy's network: basic observation and its history 2, 5, 10 and 20 ms back,
normalised with the shipped statistics, 50 -> 64 -> 64 -> 1, tanh; warm-started from ``pretrained``'s
weights), the loss (a smooth maximum over the episode of the lumbar load over the crash's bound, plus a
penalty on the stroke beyond the limit minus a margin), the Adam loop on one CPU thread, and the export of
the trained network as an SB3 PPO zip with the shipped statistics and manifest, so that every loader
(``crashseat score PATH.zip``, agents/policy.py) plays it in the real simulator.

    python -m crashseat_env.agents.twin_train --out runs/twin            # train, then evaluate on validation
    python -m crashseat_env.agents.twin_train --out runs/edge --edge 64  # with 64 edge crashes (32 select)
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import torch

from crashseat_env.physics.params import make_params
from crashseat_env.physics.pulses import FT, triangle
from crashseat_env.tasks.scenarios import range_fraction

from . import twin as tw

#: The training ranges: the shipped recipe's (agents/configs/pretrained.toml, the sampler's defaults for the
#: occupant and equipment).
RANGES = {"occupant_mass_kg": (45.0, 110.0), "equipment_kg": (0.0, 20.0), "dv_ftps": (27.0, 50.0),
          "peak_g": (27.0, 51.0)}
HISTORY_LAGS = (2, 5, 10, 20)
PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
#: The pool's seed (not the validation set's, agents/selection.py VALIDATION_SEED).
POOL_SEED = 777


def draw_crashes(n: int, seed: int = POOL_SEED, ranges: dict = RANGES, sampling: str = "uniform") -> list[dict]:
    """``n`` scenarios drawn from ``ranges`` (occupant mass, equipment, triangle dv and peak): uniformly, or with
    ``sampling="arcsine"`` more near both ends of each range (as the env's ``range_sampling``)."""
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    rng = np.random.default_rng(seed)
    keys = ("occupant_mass_kg", "equipment_kg", "dv_ftps", "peak_g")
    lo = np.array([ranges[k][0] for k in keys])
    hi = np.array([ranges[k][1] for k in keys])
    out = []
    for mass, eq, dv, pk in lo + range_fraction(rng.random((n, 4)), sampling) * (hi - lo):
        mass, eq, dv, pk = round(float(mass), 1), round(float(eq), 1), round(float(dv), 2), round(float(pk), 2)
        out.append({"occupant": mass, "equipment_kg": eq,
                    "pulse": triangle(peak_g=pk, dv_mps=dv * FT, name=f"tri{pk:g}g{dv:g}fps")})
    return out


def scenario_params(scenarios: list[dict]):
    """The MREA systems of ``scenarios`` (as the evaluation env builds them)."""
    return make_params(occupant=[s["occupant"] for s in scenarios], pulse=[s["pulse"] for s in scenarios],
                       absorber="mrea", equipment_kg=[float(s.get("equipment_kg", 0.0)) for s in scenarios])


def pool(n: int, path: Path, seed: int = POOL_SEED) -> dict:
    """The training pool: ``n`` crashes of :func:`draw_crashes` and their oracle bounds (the oracle with its
    constant-ideal start only, ``OracleSettings(starts="constant-ideal")``, about 0.5 s a crash), read from
    ``path`` when it holds the same draw, else solved and written there."""
    return _bounds(draw_crashes(n, seed), path, seed, "pool")


#: The edge pool's seed and its band of constant-ideal forces (N): crashes that a constant MREA command can still
#: keep off the end-stop, but only near the device limit (13 kN up to just below 15 kN).
EDGE_SEED = 778
EDGE_BAND_N = (13e3, 14.95e3)
#: The edge pools :func:`edge_pool` draws: ``band`` (uniform draws inside :data:`EDGE_BAND_N`) and ``corners``
#: (arcsine draws, more near the ends of every range, any a constant command keeps off the end-stop).
EDGE_KINDS = {"band": {"band_N": EDGE_BAND_N, "sampling": "uniform"},
              "corners": {"band_N": (0.0, EDGE_BAND_N[1]), "sampling": "arcsine"}}


def draw_edge_crashes(n: int, seed: int = EDGE_SEED, band_N=EDGE_BAND_N, ranges: dict = RANGES,
                      max_draws: int = 200_000, sampling: str = "uniform") -> list[dict]:
    """``n`` crashes of the training ranges at the feasibility edge: drawn (seed ``seed``, in rounds of 2048;
    ``sampling`` as :func:`draw_crashes`) and kept, in draw order, where the constant MREA command that just
    uses the whole stroke (rollout.full_stroke_constant_force) lies in ``band_N``.  A uniform pool holds few of
    them (4 of 256 above 13.5 kN), although that is where the stroke limit binds and a policy grazes the
    end-stop."""
    from crashseat_env.physics.rollout import full_stroke_constant_force

    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not (0 <= band_N[0] < band_N[1]):
        raise ValueError(f"band_N must be (low, high) with 0 <= low < high, got {band_N!r}")
    out, drawn, round_ = [], 0, 0
    while len(out) < n:
        if drawn >= max_draws:
            raise ValueError(f"only {len(out)} of {n} edge crashes in {drawn} draws: band_N {band_N!r} is too narrow")
        batch = draw_crashes(2048, seed=seed + 1000 * round_, ranges=ranges, sampling=sampling)
        force, _, ok = full_stroke_constant_force(scenario_params(batch), "mrea", dt=1e-3)
        inside = np.asarray(ok, bool) & (np.asarray(force) >= band_N[0]) & (np.asarray(force) < band_N[1])
        out += [s for s, keep in zip(batch, inside) if keep]
        drawn, round_ = drawn + 2048, round_ + 1
    return out[:n]


def _bounds(scen: list[dict], path: Path, seed: int, what: str) -> dict:
    """``scen`` with their oracle bounds (constant-ideal start), read from ``path`` when it holds the same draw,
    else solved and written there."""
    from crashseat_env.baselines.oracle import OracleSettings, solve_batch

    key = [[s["occupant"], s["equipment_kg"], s["pulse"].name] for s in scen]
    path = Path(path)
    if path.exists():
        doc = json.loads(path.read_text())
        if doc.get("key") == key:
            return {"scenarios": scen, "bound_N": np.array(doc["bound_N"]), "hit": np.array(doc["hit"])}
    t0 = time.perf_counter()
    res = solve_batch(scenario_params(scen), settings=OracleSettings(starts="constant-ideal"), progress=True)
    bound = np.array([r["peak_lumbar_N"] for r in res])
    hit = np.array([bool(r["end_stop_hit"]) for r in res])
    print(f"{what}: {len(scen)} oracle bounds in {time.perf_counter() - t0:.0f} s ({int(hit.sum())} with an "
          "end-stop hit)", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"key": key, "seed": seed, "bound_N": bound.tolist(), "hit": hit.tolist()}))
    return {"scenarios": scen, "bound_N": bound, "hit": hit}


def edge_pool(n: int, path: Path, seed: int = EDGE_SEED, kind: str = "band") -> dict:
    """The edge pool: ``n`` crashes of :func:`draw_edge_crashes` of one of :data:`EDGE_KINDS` and their oracle
    bounds, cached as :func:`pool`'s."""
    if kind not in EDGE_KINDS:
        raise ValueError(f"kind must be one of {sorted(EDGE_KINDS)}, got {kind!r}")
    return _bounds(draw_edge_crashes(n, seed, **EDGE_KINDS[kind]), path, seed, f"edge pool ({kind})")


def merge_pools(main: dict, edge: dict) -> dict:
    """One pool of ``main``'s crashes followed by ``edge``'s, with ``n_main`` = len(main's)."""
    return {"scenarios": list(main["scenarios"]) + list(edge["scenarios"]),
            "bound_N": np.concatenate([main["bound_N"], edge["bound_N"]]),
            "hit": np.concatenate([main["hit"], edge["hit"]]), "n_main": len(main["scenarios"])}


class TwinPolicy(torch.nn.Module):
    """The shipped PPO policy's deterministic network on the stacked, normalised observation: (B, 50) raw
    observations -> the normalised action (B,).  ``mean`` and ``var`` are the observation statistics (fixed)."""

    def __init__(self, mean, var, epsilon: float = 1e-8, clip_obs: float = 10.0, hidden=(64, 64)):
        super().__init__()
        mean = torch.as_tensor(np.asarray(mean, dtype=np.float64))
        self.register_buffer("mean", mean)
        self.register_buffer("std", torch.sqrt(torch.as_tensor(np.asarray(var, dtype=np.float64)) + epsilon))
        self.clip_obs = float(clip_obs)
        layers, width = [], mean.numel()
        for h in hidden:
            layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
            width = h
        self.body = torch.nn.Sequential(*layers)
        self.head = torch.nn.Linear(width, 1)
        self.double()

    def forward(self, stacked: torch.Tensor) -> torch.Tensor:
        x = torch.clamp((stacked - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        return self.head(self.body(x))[:, 0]

    def load_sb3(self, state: dict) -> None:
        """Take the actor's weights of an SB3 ActorCriticPolicy state dict (``mlp_extractor.policy_net``,
        ``action_net``)."""
        linear = [m for m in self.body if isinstance(m, torch.nn.Linear)]
        for j, lin in enumerate(linear):
            lin.weight.data.copy_(state[f"mlp_extractor.policy_net.{2 * j}.weight"])
            lin.bias.data.copy_(state[f"mlp_extractor.policy_net.{2 * j}.bias"])
        self.head.weight.data.copy_(state["action_net.weight"])
        self.head.bias.data.copy_(state["action_net.bias"])

    def sb3_state(self) -> dict:
        """The weights as the SB3 actor's state dict entries (float32)."""
        out = {}
        linear = [m for m in self.body if isinstance(m, torch.nn.Linear)]
        for j, lin in enumerate(linear):
            out[f"mlp_extractor.policy_net.{2 * j}.weight"] = lin.weight.data.float().clone()
            out[f"mlp_extractor.policy_net.{2 * j}.bias"] = lin.bias.data.float().clone()
        out["action_net.weight"] = self.head.weight.data.float().clone()
        out["action_net.bias"] = self.head.bias.data.float().clone()
        return out


def pretrained_policy(folder: Path = PRETRAINED_DIR) -> TwinPolicy:
    """:class:`TwinPolicy` with the shipped model's statistics and actor weights (``folder``/model.zip)."""
    import io
    import zipfile

    stats = json.loads((Path(folder) / "model.obs_stats.json").read_text())
    pol = TwinPolicy(stats["mean"], stats["var"], stats.get("epsilon", 1e-8), stats.get("clip_obs", 10.0))
    with zipfile.ZipFile(Path(folder) / "model.zip") as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu")
    pol.load_sb3(state)
    return pol


def rollout(policy: TwinPolicy, batch: tw.TwinBatch, leak: float = 0.0, leg_grad: bool = True,
            lags=HISTORY_LAGS, noise_std: float = 0.0, generator=None):
    """Play ``policy`` in the twin over the batch's steps: lumbar loads and strokes (steps, B), commands (N).
    With ``noise_std`` the policy sees every observation with Gaussian noise of that standard deviation (scaled
    units, clipped to the bound, as the env's ``sensor_noise_std``)."""
    from crashseat_env.tasks.task import OBS_BOUND

    def sensed(o):
        if not noise_std:
            return o
        noise = torch.randn(o.shape, dtype=o.dtype, generator=generator)
        return torch.clamp(o + noise_std * noise, -OBS_BOUND, OBS_BOUND)

    state, obs = tw.initial(batch)
    hist = [sensed(obs)]
    loads, strokes, cmds = [], [], []
    for k in range(batch.steps):
        stacked = torch.cat([hist[k]] + [hist[max(k - lag, 0)] for lag in lags], dim=1)
        cmd = tw.action_to_force(policy(stacked), leak)
        state, _, obs = tw.twin_step(batch, state, k, cmd, leg_grad)
        hist.append(sensed(obs))
        loads.append(tw.lumbar(batch, state.x))
        strokes.append(-state.x[:, tw.SEAT])
        cmds.append(cmd)
    return torch.stack(loads), torch.stack(strokes), torch.stack(cmds)


def loss_terms(loads, strokes, bound, limit, tau: float, margin_m: float, stroke_weight: float = 30.0):
    """Per crash (B,): the smooth peak (``tau`` log-sum-exp over time of load / bound; ``tau`` -> 0 is the
    peak ratio) and the stroke penalty (``stroke_weight`` x the relative stroke beyond limit - margin, plus its
    square x 100 stroke_weight)."""
    ratio = loads / bound[None]
    smooth = tau * torch.logsumexp(ratio / tau, dim=0)
    over = torch.relu(strokes.max(dim=0).values - (limit - margin_m)) / limit
    return smooth, stroke_weight * (over + 100.0 * over * over)


def train(pool_doc: dict, iterations: int = 1000, batch_size: int = 32, steps: int = 180, lr: float = 1e-4,
          tau=(0.02, 0.003), margin_m: float = 0.003, worst_weight: float = 0.0, seed: int = 0, policy=None,
          leak: float = 0.02, leg_grad: bool = True, log_every: int = 20, clip_grad: float = 1.0,
          time_limit_s: float | None = None, eval_every: int = 25, eval_size: int = 64, lr_end: float | None = None,
          noise_std: float = 0.0, lag_range=(0.0, 0.0), eval_edge: int = 0):
    """Adam on the twin's loss over batches drawn from the pool; returns (policy, history of dicts).

    Every ``eval_every`` iterations the policy is played in the twin (no gradient) on ``eval_size`` fixed crashes
    of the pool, scored as the validation score is (mean + worst peak / bound, plus one per stroke past the
    limit, averaged); the best weights seen are the ones returned (``history`` marks the evaluations).
    ``noise_std`` and ``lag_range`` train for the robust condition: sensor noise on what the policy sees and an MR
    lag drawn per crash and iteration from the range (the evaluation then uses the range's middle and the noise,
    with a fixed noise draw).  A pool merged with an edge pool (:func:`merge_pools`, ``n_main``) is trained on
    whole; its evaluation crashes are the first ``eval_size`` of the main pool and the first ``eval_edge`` of the
    edge pool, so that the kept iterate is scored where the stroke limit binds too."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    policy = policy or pretrained_policy()
    # crashes the oracle itself cannot keep off the end-stop are left out: the twin has no end-stop, and no
    # command keeps them off it (their penalty would have no gradient but the clip's leak)
    keep = np.nonzero(~np.asarray(pool_doc["hit"], dtype=bool))[0]
    scen = [pool_doc["scenarios"][i] for i in keep]
    bound = torch.as_tensor(np.asarray(pool_doc["bound_N"], dtype=np.float64)[keep])
    print(f"training on {len(scen)} crashes of the pool ({len(pool_doc['scenarios']) - len(scen)} left out: the "
          "oracle hits the end-stop there)", flush=True)
    full = tw.TwinBatch.from_params(scenario_params(scen), steps)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    history = []
    n_main = int(np.sum(keep < pool_doc.get("n_main", len(pool_doc["scenarios"]))))
    if eval_edge < 0 or eval_edge > len(scen) - n_main:
        raise ValueError(f"eval_edge must be in [0, {len(scen) - n_main}] (the edge crashes kept), got {eval_edge}")
    eval_idx = np.concatenate([np.arange(min(eval_size, n_main)), n_main + np.arange(eval_edge)])
    eval_batch = full.select(eval_idx)
    robust = bool(noise_std) or lag_range[1] > 0
    if robust:
        eval_batch = eval_batch.with_lag(np.full(eval_batch.n, 0.5 * (lag_range[0] + lag_range[1])))
    best = (float("inf"), None, -1)

    def evaluate(it):
        nonlocal best
        with torch.no_grad():
            loads, strokes, _ = rollout(policy, eval_batch, noise_std=noise_std,
                                        generator=torch.Generator().manual_seed(12345))
            peak = (loads / bound[eval_idx][None]).max(dim=0).values
            past = (strokes.max(dim=0).values > eval_batch.stroke_limit).double()
        score = float((peak + past).mean() + peak.max())
        if score < best[0]:
            best = (score, {k: v.clone() for k, v in policy.state_dict().items()}, it)
        print(f"eval it {it:5d}: twin score {score:.4f} (mean {float(peak.mean()):.4f} worst {float(peak.max()):.4f} "
              f"past limit {int(past.sum())}); best {best[0]:.4f} at {best[2]}", flush=True)
        return {"it": it, "eval_score": score, "eval_mean": float(peak.mean()), "eval_worst": float(peak.max()),
                "eval_past_limit": int(past.sum())}

    t0 = time.perf_counter()
    for it in range(iterations):
        if eval_every and it % eval_every == 0:
            history.append(evaluate(it))
        frac = it / max(iterations - 1, 1)
        t_now = tau[0] * (tau[1] / tau[0]) ** frac         # geometric annealing
        if lr_end is not None:                              # cosine decay
            for group in opt.param_groups:
                group["lr"] = lr_end + (lr - lr_end) * 0.5 * (1.0 + math.cos(math.pi * frac))
        idx = rng.choice(len(scen), size=batch_size, replace=False)
        b = full.select(idx)
        if lag_range[1] > 0:
            b = b.with_lag(rng.uniform(lag_range[0], lag_range[1], size=batch_size))
        loads, strokes, _ = rollout(policy, b, leak, leg_grad, noise_std=noise_std)
        smooth, pen = loss_terms(loads, strokes, bound[idx], b.stroke_limit, t_now, margin_m)
        per = smooth + pen
        loss = per.mean()
        if worst_weight:
            loss = loss + worst_weight * t_now * torch.logsumexp(per / t_now, dim=0)
        opt.zero_grad()
        loss.backward()
        gn = float(torch.nn.utils.clip_grad_norm_(policy.parameters(), clip_grad))
        opt.step()
        with torch.no_grad():
            peak = (loads / bound[idx][None]).max(dim=0).values
            over = (strokes.max(dim=0).values > b.stroke_limit)
        rec = {"it": it, "loss": float(loss.detach()), "peak_mean": float(peak.mean()), "peak_max": float(peak.max()),
               "over_limit": int(over.sum()), "grad_norm": gn, "tau": t_now, "s": time.perf_counter() - t0}
        history.append(rec)
        if it % log_every == 0 or it == iterations - 1:
            print(f"it {it:5d}  loss {rec['loss']:.4f}  peak/bound mean {rec['peak_mean']:.4f} max "
                  f"{rec['peak_max']:.4f}  past limit {rec['over_limit']}  |g| {gn:.3g}  tau {t_now:.4f}  "
                  f"{rec['s']:.0f} s", flush=True)
        if time_limit_s is not None and time.perf_counter() - t0 > time_limit_s:
            print(f"time limit {time_limit_s:.0f} s reached at iteration {it}", flush=True)
            break
    if eval_every:
        history.append(evaluate(it + 1))
        policy.load_state_dict(best[1])
        print(f"kept the weights of iteration {best[2]} (twin score {best[0]:.4f})", flush=True)
    return policy, history


def export(policy: TwinPolicy, out_zip, extra: dict | None = None, base: Path = PRETRAINED_DIR) -> Path:
    """Write ``policy`` as an SB3 PPO unit at ``out_zip``: the shipped model (``base``/model.zip) with its actor's
    weights replaced (the same net_arch; the critic and log-std are kept, unused by the deterministic policy),
    the shipped observation statistics and a manifest of the shipped pipeline (basic, history 2/5/10/20,
    normalised, absolute actions), so that ``crashseat score OUT_ZIP`` and agents/policy.py load it."""
    from stable_baselines3 import PPO

    from .pipeline import _write_manifest, read_unit, stats_path

    out_zip = Path(out_zip)
    out_zip.parent.mkdir(parents=True, exist_ok=True)
    model = PPO.load(str(Path(base) / "model.zip"), device="cpu")
    state = model.policy.state_dict()
    state.update(policy.sb3_state())
    model.policy.load_state_dict(state)
    model.save(str(out_zip))
    stats = stats_path(out_zip)
    shutil.copyfile(Path(base) / "model.obs_stats.json", stats)
    pipeline, _, _ = read_unit(Path(base) / "model.zip")
    _write_manifest(out_zip, pipeline, stats, extra or {})
    return out_zip


#: The seed of the corners validation set (:func:`validation_score` with ``sampling="arcsine"``): not the
#: validation set's, not a pool's.
CORNERS_VALIDATION_SEED = 20261216


def validation_score(model_zip, env_kwargs: dict | None = None, sampling: str = "uniform") -> dict:
    """The validation score (agents/selection.py: mean + worst peak / bound plus hits on the 48 validation
    crashes of the shipped ranges) of a model unit, played in the real simulator (under ``env_kwargs``' noise and
    lag, against the oracle bound under them, as train.py's robust runs are selected).  ``sampling="arcsine"``:
    the same score on the corners validation set, an arcsine Latin hypercube of the ranges (seed
    :data:`CORNERS_VALIDATION_SEED`), where the ranges' ends meet; the shipped v3 was kept by the sum of the two."""
    from crashseat_env.evaluation import evaluate as ev

    from .policy import load_sb3_policy
    from .prefetch import oracle_peaks
    from .selection import VALIDATION_SEED, selection_score, validation_grid

    seed = CORNERS_VALIDATION_SEED if sampling == "arcsine" else VALIDATION_SEED
    grid = validation_grid({**{k: list(v) for k, v in RANGES.items()}, "validation_scenarios": 48}, seed=seed,
                           sampling=sampling)
    bound = oracle_peaks(grid, env_kwargs)
    records = ev.run_policy(load_sb3_policy(model_zip), grid, env_kwargs=env_kwargs)["records"]
    return selection_score("validation", records, bound)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.agents.twin_train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/twin"), help="run folder (model.zip, history.json)")
    ap.add_argument("--pool", type=int, default=256, help="training crashes (oracle bounds solved once, cached)")
    ap.add_argument("--pool-file", type=Path, default=None, help="the pool's bounds file (default OUT/pool.json)")
    ap.add_argument("--iterations", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=180, help="control steps rolled out (ms)")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--tau", type=float, nargs=2, default=(0.02, 0.003), help="smooth-max temperature, start end")
    ap.add_argument("--margin-mm", type=float, default=3.0, help="stroke margin below the limit (mm)")
    ap.add_argument("--worst-weight", type=float, default=0.0, help="weight of the batch's smooth worst crash")
    ap.add_argument("--lr-end", type=float, default=None, help="learning rate at the end (cosine decay; default: --lr)")
    ap.add_argument("--no-leg-grad", action="store_true", help="the leg force without gradient")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.0, help="sensor noise std (scaled units) the policy sees")
    ap.add_argument("--lag", type=float, nargs=2, default=(0.0, 0.0), help="MR lag range (s), drawn per crash")
    ap.add_argument("--time-limit", type=float, default=None, help="stop training after this many seconds")
    ap.add_argument("--edge", type=int, default=0,
                    help="crashes at the feasibility edge added to the pool (draw_edge_crashes; default none)")
    ap.add_argument("--edge-file", type=Path, default=None, help="the edge pool's bounds file (default OUT/edge.json)")
    ap.add_argument("--edge-kind", choices=sorted(EDGE_KINDS), default="band",
                    help="band: uniform draws whose constant-ideal force is 13-14.95 kN; corners: arcsine draws, "
                         "more near the ends of every range (default band)")
    ap.add_argument("--eval-edge", type=int, default=None,
                    help="edge crashes among the evaluation crashes that pick the kept iterate (default half of --edge)")
    ap.add_argument("--init", type=Path, default=None,
                    help="start from the unit in this folder (model.zip, model.obs_stats.json; default: pretrained)")
    a = ap.parse_args(argv)
    for name, v, lo in (("--pool", a.pool, 1), ("--iterations", a.iterations, 1), ("--batch", a.batch, 1),
                        ("--steps", a.steps, 1)):
        if v < lo:
            ap.error(f"{name} must be at least {lo}, got {v}")
    if a.batch > a.pool:
        ap.error(f"--batch ({a.batch}) must not exceed --pool ({a.pool})")
    for name, v in (("--lr", a.lr), ("--lr-end", a.lr if a.lr_end is None else a.lr_end)):
        if not (v > 0 and math.isfinite(v)):
            ap.error(f"{name} must be a positive number, got {v}")
    if a.edge < 0:
        ap.error(f"--edge must be at least 0, got {a.edge}")
    eval_edge = a.edge // 2 if a.eval_edge is None else a.eval_edge
    if not 0 <= eval_edge <= a.edge:
        ap.error(f"--eval-edge must be in [0, --edge ({a.edge})], got {eval_edge}")
    if not 0 <= a.margin_mm < 50:
        ap.error(f"--margin-mm must be in [0, 50), got {a.margin_mm}")
    if not 0 <= a.noise <= 1:
        ap.error(f"--noise must be in [0, 1], got {a.noise}")
    if not 0 <= a.lag[0] <= a.lag[1] <= 0.1:
        ap.error(f"--lag must be low <= high within [0, 0.1] s, got {a.lag}")
    if not (0 < a.tau[1] <= a.tau[0]):
        ap.error(f"--tau must be two positive numbers, start >= end, got {a.tau}")
    torch.set_num_threads(1)
    doc = pool(a.pool, a.pool_file or a.out / "pool.json")
    if a.edge:
        edge = edge_pool(a.edge, a.edge_file or a.out / "edge.json", kind=a.edge_kind)
        eval_edge = min(eval_edge, int(np.sum(~edge["hit"])))
        doc = merge_pools(doc, edge)
    init = None
    if a.init is not None:
        if not ((a.init / "model.zip").is_file() and (a.init / "model.obs_stats.json").is_file()):
            ap.error(f"--init must be a folder holding model.zip and model.obs_stats.json, got {str(a.init)!r}")
        init = pretrained_policy(a.init)
    t0 = time.perf_counter()
    policy, history = train(doc, a.iterations, a.batch, a.steps, a.lr, tuple(a.tau), a.margin_mm / 1000.0,
                            a.worst_weight, a.seed, init, leg_grad=not a.no_leg_grad, time_limit_s=a.time_limit,
                            lr_end=a.lr_end, noise_std=a.noise, lag_range=tuple(a.lag), eval_edge=eval_edge)
    seconds = time.perf_counter() - t0
    out_zip = export(policy, a.out / "model.zip", {"trained_by": "agents/twin_train.py (BPTT through the twin)"},
                     base=a.init or PRETRAINED_DIR)
    (a.out / "history.json").write_text(json.dumps({"args": {k: str(v) for k, v in vars(a).items()},
                                                    "train_seconds": seconds, "history": history}))
    print(f"trained in {seconds:.0f} s; model {out_zip}", flush=True)
    condition = None
    if a.noise or a.lag[1] > 0:             # as agents.evaluation_condition: the noise, the lag range's middle
        condition = {"sensor_noise_std": a.noise, "mr_lag_s": 0.5 * (a.lag[0] + a.lag[1])}
    val = validation_score(out_zip, condition)
    corners = validation_score(out_zip, condition, sampling="arcsine")
    (a.out / "validation.json").write_text(json.dumps({**val, "corners": corners}))
    for what, v in (("validation", val), ("corners validation", corners)):
        print(f"{what} (real simulator): score {v['score']:.4f}  mean {v['mean_peak_over_bound']:.4f}  worst "
              f"{v['worst_peak_over_bound']:.4f}  hits {v['end_stop_hits']}", flush=True)
    print(f"sum of the two: {val['score'] + corners['score']:.4f} (the rule that kept the shipped v3)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
