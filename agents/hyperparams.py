"""Per-algorithm hyperparameter defaults for ``train.py``.

Where they come from: the project's own study, ``python -m
benchmarks.train_study``, whose figures are in docs/TRAINING_STUDY.md.  The
PPO rollout sizes (64 systems, n_steps 128, batch 2048, 5 epochs) are the
first configuration that trained stably.  At equal experience (1M steps of
1 ms) the study then compared the exploration noise (initial std 1, e^-1.5,
gSDE), the discount and GAE horizon (gamma 0.995 / lambda 0.95 against
0.999 / 0.98: at 1 ms per step the former's credit horizon of about 20 steps
is shorter than the 30-60 ms between a command and the lumbar peak it
shapes) and holding each decision for 2 or 5 ms.  An initial std of e^-1.5
was the one large gain (std 1 saturates the command at random every
millisecond); gamma 0.999 / lambda 0.98 was a small further one; gSDE and
5 ms decisions were worse, 2 ms decisions about as good in less wall time.
At 3M steps, 256 systems, 128x128 networks, a
linear learning-rate decay, a larger peak weight and wider pulse ranges
did no better than the seed-to-seed spread (1.080-1.093 mean peak/bound
over 3 seeds); 10M steps on 256 systems did a little better (1.074 and
1.096 over 2 seeds).  The two changes that helped at 10M steps are not
hyperparameters of the algorithm but of train.py (its defaults since):
showing the policy its observations 2, 5, 10 and 20 ms ago
(``history_lags``: 1.071 and 1.066 over 2 seeds, and far fewer end-stop
touches; under sensor noise and MR lag the gain is large) and moving the
training pulse ranges out to 27-50 ft/s and 27-51 g, so that the
evaluation's mildest pulse (30 ft/s, 30 g) is no longer the corner of the
training set (1.048, 1.065 and 1.062 over 3 seeds, worst case 1.16-1.19
instead of 1.23).  Wider still (24 ft/s, 24 g), a 40-120 kg occupant range, a 40 ms
lag, an end-stop event weight of 0.3, peak_rel on top of peak, selecting
the best model by the bound, 128x128 networks and 10 PPO epochs were no
better (one or two seeds each).  Over three seeds each, a peak weight of 3,
the ``stopping`` observation and both together were no better either
(three-seed averages of mean plus worst peak/bound 2.220, 2.231 and 2.220
against 2.235; the seed-to-seed spread is about 0.02), nor, with one seed each, were 20M
steps, equipment up to 25 kg, a learning rate of 1e-4, a clip range of
0.1, gamma 1 or 512 systems, nor, over two seeds, drawing every training
range with arcsine density so that the edges and corners of the box come
up more often (``range_sampling``: 1.056/1.195 and 1.079/1.176).  For a robust run, keeping the best model by grid
evaluations under the run's own noise and mean lag (``eval_condition``,
train.py's default since) kept a better model for seed 0 (mean/worst
peak/bound under noise and lag 1.059/1.145 against 1.071/1.161) and the
same one for seed 1.  The ``stopping`` observation on top of that was no
better under noise (three-seed averages 1.060/1.146 against 1.061/1.145).
Keeping the best model on 48 validation crashes drawn from the training
ranges instead of on the default grid (``select_by`` validation, train.py's
default since, agents/selection.py) was adopted because the grids that
docs/RESULTS.md scores then stay unseen by the selection, at no measurable
cost: over three seeds the average of mean plus worst peak/bound was 2.220
against 2.235 nominal (seed 0: 1.039/1.158 against 1.048/1.186) and 2.212
against 2.206 robust, under noise and lag (seed 0: 1.064/1.154 against
1.059/1.145); the rule, set before the third seeds ran, was to adopt it
unless it was worse by more than 0.01.  Lowering the IARV exceedance weight
from 10 to 3 or 1 was worse (1.077/1.234 and 1.085/1.261, one seed each).
With validation selection, a peak weight of 3 (no better than 1 over three
seeds when the default grid selected) gave 1.046/1.180, 1.043/1.102 and
1.059/1.133 over seeds 0-2 (average of mean plus worst 2.187 against 2.220),
and lower validation scores too (2.322, 2.176, 2.240 against 2.270, 2.284,
2.298); agents/configs/pretrained.toml ships the run with the lowest
validation score of those six, peak 3 seed 1.
Tried and not kept: a reward paid per crash over its full-stroke
load (``peak_rel``), cloning the oracle before PPO (``imitation_scenarios``),
a scheduled or lower initial action noise, relative actions
(``action_mapping``) and observing the body's internal state; outside the
study, fine-tuning the old shipped model at a lower learning rate and an
evolution-strategies polish of it (both no better).  Figures are the best
model's mean peak/bound over both grids of docs/RESULTS.md.
Running torch, OpenMP and BLAS on one thread each is several times faster
on 2 cores than on two (train.py sets it).  SAC and TD3 use Stable-Baselines3's defaults with a larger
batch and gradient steps matched to the number of systems; SAC with them
(gamma 0.999, 1M steps) trained a worse policy than PPO in several times the
wall time, and so did TD3 (1.384 mean peak/bound against SAC's 1.244).
"""
from __future__ import annotations

ALGORITHMS = ("ppo", "sac", "td3")

DEFAULTS = {
    "ppo": {"n_steps": 128, "batch_size": 2048, "n_epochs": 5, "learning_rate": 3e-4, "gamma": 0.999,
            "gae_lambda": 0.98, "clip_range": 0.2, "ent_coef": 0.0, "policy_kwargs": {"log_std_init": -1.5}},
    "sac": {"buffer_size": 300_000, "batch_size": 1024, "learning_rate": 3e-4, "gamma": 0.995,
            "learning_starts": 5_000, "train_freq": 1, "gradient_steps": 4},
    "td3": {"buffer_size": 300_000, "batch_size": 1024, "learning_rate": 3e-4, "gamma": 0.995,
            "learning_starts": 5_000, "train_freq": 1, "gradient_steps": 4},
}


def hyperparams(algo: str) -> dict:
    if algo not in DEFAULTS:
        raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGORITHMS)}")
    return dict(DEFAULTS[algo])
