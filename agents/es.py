"""Evolution-strategies polish of a trained PPO actor on its deterministic performance.

PPO improves the *stochastic* policy it explores with; the controller that is
evaluated (and shipped) is its deterministic mean, and in this task the
exploration noise itself raises the lumbar peak, so PPO settles on commands
that are conservative for the noise-free policy.  This module owns a second
stage that ``train.py`` runs when ``es_generations`` > 0: OpenAI-style
evolution strategies (antithetic Gaussian perturbations of the actor's
weights, centred-rank fitness shaping, Adam) on the mean noise-free episode
return of a fresh batch of training scenarios each generation.

The whole population plays in one batched simulator: member ``i`` drives
systems ``i*B .. (i+1)*B - 1`` with its own weights (a batched NumPy forward
pass of the actor: Tanh MLP, then the linear action head), every member on
the same ``B`` scenarios (common random numbers).  The fitness is the task
reward with weights :data:`ES_REWARD_WEIGHTS`: each crash's peak lumbar load
over its full-stroke load (the ratio-to-bound measure, scenario by scenario),
and the end-stop penalties of the training reward.
"""
from __future__ import annotations

import numpy as np

#: The fitness of one crash: -(peak - static lumbar) / full-stroke load, -1 and -energy (kJ) on an end-stop hit.
ES_REWARD_WEIGHTS = {"peak": 0.0, "peak_rel": 1.0, "iarv": 0.0, "iarv_event": 0.0, "end_stop_event": 1.0,
                     "end_stop_energy": 1.0}


def actor_layers(model) -> list[tuple[np.ndarray, np.ndarray]]:
    """(weight (out, in), bias (out,)) of each Linear layer of the PPO actor, input to action."""
    import torch

    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    acts = [m for m in policy.mlp_extractor.policy_net if not isinstance(m, torch.nn.Linear)]
    if not all(isinstance(a, torch.nn.Tanh) for a in acts) or len(acts) != len(linears):
        raise ValueError("the ES polish needs a PPO actor of Linear + Tanh layers (SB3's default MlpPolicy)")
    return [(m.weight.detach().cpu().numpy().astype(np.float64), m.bias.detach().cpu().numpy().astype(np.float64))
            for m in linears + [policy.action_net]]


def flatten(layers) -> np.ndarray:
    return np.concatenate([np.concatenate([w.ravel(), b]) for w, b in layers])


def unflatten(theta: np.ndarray, like) -> list[tuple[np.ndarray, np.ndarray]]:
    """``theta`` (..., P) back into layers shaped like ``like``, with the leading dims kept."""
    out, k = [], 0
    lead = theta.shape[:-1]
    for w, b in like:
        nw, nb = w.size, b.size
        out.append((theta[..., k:k + nw].reshape(lead + w.shape), theta[..., k + nw:k + nw + nb].reshape(lead + b.shape)))
        k += nw + nb
    return out


def load_actor(model, theta: np.ndarray) -> None:
    """Write flat actor weights ``theta`` into the SB3 model."""
    import torch

    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)] + [policy.action_net]
    for m, (w, b) in zip(linears, unflatten(theta, actor_layers(model))):
        with torch.no_grad():
            m.weight.copy_(torch.as_tensor(w, dtype=m.weight.dtype))
            m.bias.copy_(torch.as_tensor(b, dtype=m.bias.dtype))


def population_actions(layers, x: np.ndarray) -> np.ndarray:
    """Actions (P, B) of P actors (layers with a leading P dim) on inputs x (P, B, d)."""
    h = x
    for j, (w, b) in enumerate(layers):
        h = np.einsum("pbi,poi->pbo", h, w) + b[:, None, :]
        if j < len(layers) - 1:
            h = np.tanh(h)
    return h[..., 0]


def draw_scenarios(ranges: dict, n: int, rng: np.random.Generator) -> dict:
    """``n`` scenarios uniform in train.py's ranges, as per-system reset options of the native env."""
    from crashseat_env.pulses import FT, triangle

    u = {k: rng.uniform(lo, hi, n) for k, (lo, hi) in ranges.items()}
    pulses = [triangle(peak_g=g, dv_mps=v * FT) for g, v in zip(u["peak_g"], u["dv_ftps"])]
    return {"occupant": list(u["occupant_mass_kg"]), "pulse": pulses, "equipment_kg": list(u["equipment_kg"]),
            "mr_lag_s": list(u["mr_lag_s"])}


class PopulationRollout:
    """Episode returns of P actors on B shared scenarios, in one batched simulator of P * B systems."""

    def __init__(self, members: int, scenarios: int, obs_rms, clip_obs: float, epsilon: float = 1e-8,
                 history_lags=(), sensor_noise_std: float = 0.0):
        from gymnasium.vector import AutoresetMode

        from crashseat_env.env import CrashSeatVectorEnv

        self.p, self.b = members, scenarios
        self.env = CrashSeatVectorEnv(members * scenarios, action_space="normalized",
                                      autoreset_mode=AutoresetMode.NEXT_STEP, reward_weights=ES_REWARD_WEIGHTS,
                                      sensor_noise_std=sensor_noise_std)
        self.mean = None if obs_rms is None else np.asarray(obs_rms.mean)
        self.std = None if obs_rms is None else np.sqrt(np.asarray(obs_rms.var) + epsilon)
        self.clip = clip_obs
        self.history_lags = tuple(history_lags)

    def returns(self, layers, scenarios: dict, seed: int) -> np.ndarray:
        """Mean episode return per member (P,)."""
        from .wrappers import ObsHistory

        opts = {k: v * self.p for k, v in scenarios.items()}
        obs, _ = self.env.reset(seed=seed, options={**opts, "randomize": False})
        hist = ObsHistory(self.history_lags) if self.history_lags else None
        if hist is not None:
            hist.start(obs)
        n = self.p * self.b
        total = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        while alive.any():
            x = obs if hist is None else hist.stacked()
            if self.mean is not None:
                x = np.clip((x - self.mean) / self.std, -self.clip, self.clip)
            a = np.clip(population_actions(layers, x.reshape(self.p, self.b, -1)).reshape(n), -1.0, 1.0)
            obs, reward, term, trunc, _ = self.env.step(a[:, None].astype(np.float32))
            total += np.where(alive, reward, 0.0)
            alive &= ~(term | trunc)
            if hist is not None:
                hist.push(obs)
        return total.reshape(self.p, self.b).mean(axis=1)


def centered_ranks(f: np.ndarray) -> np.ndarray:
    ranks = np.empty(len(f))
    ranks[np.argsort(f)] = np.arange(len(f))
    return ranks / (len(f) - 1) - 0.5


class Adam:
    def __init__(self, n: int, lr: float, beta1: float = 0.9, beta2: float = 0.999, eps: float = 1e-8):
        self.m, self.v, self.t = np.zeros(n), np.zeros(n), 0
        self.lr, self.b1, self.b2, self.eps = lr, beta1, beta2, eps

    def step(self, grad: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * grad
        self.v = self.b2 * self.v + (1 - self.b2) * grad ** 2
        mhat = self.m / (1 - self.b1 ** self.t)
        vhat = self.v / (1 - self.b2 ** self.t)
        return self.lr * mhat / (np.sqrt(vhat) + self.eps)


def polish(model, obs_rms, clip_obs: float, ranges: dict, generations: int, pairs: int = 16, scenarios: int = 64,
           sigma: float = 0.02, learning_rate: float = 0.005, seed: int = 0, history_lags=(),
           sensor_noise_std: float = 0.0, callback=None, progress: bool = True) -> dict:
    """Improve ``model``'s actor in place by ES; ``callback(generation, model)`` runs every generation after the
    update (train.py evaluates and keeps the best there).  Returns the fitness history."""
    from tqdm import tqdm

    like = actor_layers(model)
    theta = flatten(like)
    rng = np.random.default_rng(seed)
    pop = PopulationRollout(2 * pairs + 1, scenarios, obs_rms, clip_obs, history_lags=history_lags,
                            sensor_noise_std=sensor_noise_std)
    opt = Adam(theta.size, learning_rate)
    history = []
    bar = tqdm(range(generations), desc="ES polish", unit="gen", disable=not progress, mininterval=1.0)
    for gen in bar:
        eps = rng.standard_normal((pairs, theta.size))
        members = np.concatenate([theta[None], theta + sigma * eps, theta - sigma * eps])
        f = pop.returns(unflatten(members, like), draw_scenarios(ranges, scenarios, rng), seed=int(rng.integers(2**31)))
        shaped = centered_ranks(f[1:])
        grad = (shaped[:pairs] - shaped[pairs:]) @ eps / (2 * pairs * sigma)
        theta = theta + opt.step(grad)
        history.append({"generation": gen, "centre_return": float(f[0]), "best_member_return": float(f.max())})
        bar.set_postfix(centre=f"{f[0]:.4f}")
        load_actor(model, theta)
        if callback is not None:
            callback(gen, model)
    return {"history": history, "generations": generations, "pairs": pairs, "scenarios": scenarios, "sigma": sigma,
            "learning_rate": learning_rate}
