"""``train --learner ppo``: a neural policy on the robot's continuous state, learned by PPO.

The paper's learner sees a few coarse bins of each target's CVA state; a shot needs more (the
ball's motion, fine aim, where the goal went when it left the image; docs/learning.md). This
learner keeps what the robot's own camera and models give and nothing else, as numbers:

- per target of the role's task module (the shooter: ball and goal; the passer: ball and
  shooter) its whole CVA state s(t) (zeros while lost), carried by the model for ``--carry``
  steps after the target leaves the image (default 10 here), whether it is in view, whether
  it has a state, the steps since it was seen (capped at ``max_age``) and the image side it
  was last seen on;
- the previous action, one-hot: the command lag of a steered robot.

Proximal policy optimisation (Schulman et al. 2017, the clipped objective, GAE(lambda)) trains
a softmax policy and a value net, two tanh layers each (:mod:`vslearn.rl.net`), on batches of
``batch_episodes`` whole episodes of the role's task scenario in the pymunk world, with the
task module's rewards and the same potential-based shaping as the paper's learner. The inputs
are standardised by running moments of everything seen. Rollouts run on the executor (their
episodes are pure functions of the policy, the seed and the update), the update in the parent,
so a run is the same for any number of workers. The policy kept is the last one; greedy
evaluations on a fixed set of episodes trace its progress.

It needs the world (``--env sim``): PPO learns on-policy, from episodes of the policy it is
improving, which logged data and the models' rollouts cannot give.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from vslearn.actions import N_ACTIONS
from vslearn.rl.estimator import HIGH, LOW, UNSEEN
from vslearn.rl.modular import COMPOSITE_SCENARIO, role_modules
from vslearn.rl.net import Adam, backward, forward, init_mlp, logits, softmax
from vslearn.rl.shaping import module_potential
from vslearn.sysid.linalg import single_threaded_blas

#: stream tags of the generators, so that training and evaluation episodes never coincide
_TRAIN, _EVAL = 0x7070, 0xE7A1
CLIP_INPUT = 5.0  # standardised inputs are clipped to +-5 sd


@dataclass
class PPOSettings:
    """PPO's settings (``[train.ppo]`` in a --config file); stored in policy.json."""

    hidden: int = 64  # units of each of the two tanh layers (policy and value net)
    lr: float = 1e-3  # Adam step of the policy (3e-4: slow and seed-bound take-off)
    value_lr: float = 1e-3  # Adam step of the value net
    clip: float = 0.2  # the ratio's clip range
    epochs: int = 4  # passes over a batch
    minibatch: int = 512  # steps per gradient step
    entropy: float = 0.01  # weight of the policy's entropy in the objective
    gamma: float = 0.99
    lam: float = 0.95  # GAE's lambda
    batch_episodes: int = 100  # whole episodes per update
    max_grad_norm: float = 0.5
    eval_every: int = 10  # updates between greedy evaluations
    eval_episodes: int = 100  # the fixed set of episodes each greedy evaluation plays
    max_age: int = 10  # the steps-since-seen input saturates here
    candidates: int = 1  # runs from their own seeds; the best at the probe goes on
    probe: float = 0.1  # share of the episodes each candidate plays before the choice
    full_play: float = 0.0  # shooter: share of its episodes in full play with the --passer
    critic_warmup: int = 3  # --init-policy: updates that fit the fresh value net alone

    def check(self) -> None:
        from vslearn.errors import VslearnError

        names = ("hidden", "epochs", "minibatch", "batch_episodes", "eval_every", "max_age")
        for name in (*names, "candidates"):
            if int(getattr(self, name)) < 1:
                raise VslearnError(f"ppo.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("eval_episodes", "critic_warmup"):
            if int(getattr(self, name)) < 0:
                raise VslearnError(f"ppo.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("lr", "value_lr", "clip", "max_grad_norm"):
            if not float(getattr(self, name)) > 0:
                raise VslearnError(f"ppo.{name} must be > 0, got {getattr(self, name)}")
        for name in ("gamma", "lam"):
            if not 0.0 <= float(getattr(self, name)) <= 1.0:
                raise VslearnError(f"ppo.{name} must be in [0, 1], got {getattr(self, name)}")
        if not float(self.entropy) >= 0:
            raise VslearnError(f"ppo.entropy must be >= 0, got {self.entropy}")
        if not 0.0 <= float(self.full_play) <= 1.0:
            raise VslearnError(f"ppo.full_play must be in [0, 1], got {self.full_play}")
        if not 0.0 < float(self.probe) < 1.0:
            raise VslearnError(f"ppo.probe must be in (0, 1), got {self.probe}")
        if int(self.candidates) > 1 and int(self.eval_episodes) < 1:
            raise VslearnError("ppo.candidates > 1 needs ppo.eval_episodes >= 1 to choose by")


def task_module(role: str):
    """The role's task module (its targets, rewards, scenario, success event)."""
    return role_modules(role)[0]


def task_keys(role: str) -> list[str]:
    """The model keys the policy reads: the role's task module's targets."""
    return [f"{role}/{t}" for t in task_module(role).targets]


class StateInputs:
    """The policy's input vector from the robot's estimators (module docstring)."""

    def __init__(self, keys: list[str], dims: list[int], max_age: int, n_actions: int = N_ACTIONS):
        self.keys, self.dims = list(keys), [int(d) for d in dims]
        self.max_age, self.n_actions = int(max_age), int(n_actions)
        self.size = sum(d + 5 for d in self.dims) + self.n_actions
        self.reset()

    def reset(self) -> None:
        self.age = dict.fromkeys(self.keys, self.max_age)

    def __call__(self, estimators: dict, states: dict, prev_action: int | None) -> np.ndarray:
        x = np.zeros(self.size)
        at = 0
        age = self.age
        for key, d in zip(self.keys, self.dims, strict=True):
            # an environment without estimators (a test's, another simulator's) gives states
            est = estimators.get(key) if estimators else None
            s = states.get(key)
            seen = s is not None if est is None else est.in_view
            side = UNSEEN if est is None else est.side
            age[key] = 0 if seen else min(age[key] + 1, self.max_age)
            if s is not None:
                x[at : at + d] = s[:d]
            # element by element: a tuple into a slice costs more than the five of them
            x[at + d] = seen
            x[at + d + 1] = s is not None
            x[at + d + 2] = age[key] / self.max_age
            x[at + d + 3] = side == LOW
            x[at + d + 4] = side == HIGH
            at += d + 5
        if prev_action is not None:
            x[at + int(prev_action)] = 1.0
        return x


class Normaliser:
    """Running mean and variance of the inputs (Chan's merge of batch moments)."""

    def __init__(self, size: int):
        self.count = 0.0
        self.mean = np.zeros(size)
        self.m2 = np.zeros(size)

    def scale(self) -> np.ndarray:
        if self.count < 2:
            return np.ones_like(self.mean)
        return np.sqrt(self.m2 / self.count) + 1e-6

    def update(self, X: np.ndarray) -> None:
        n = len(X)
        if not n:
            return
        mean, var = X.mean(axis=0), X.var(axis=0)
        delta, total = mean - self.mean, self.count + n
        self.m2 = self.m2 + var * n + delta**2 * self.count * n / total
        self.mean = self.mean + delta * n / total
        self.count = total


def scaled(X: np.ndarray, mean: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Inputs standardised by the moments they were played with, clipped (the ufuncs in
    place: this runs every rollout step, and np.clip's wrapper costs more than the work)."""
    z = np.subtract(X, mean)
    np.divide(z, scale, out=z)
    np.maximum(z, -CLIP_INPUT, out=z)
    return np.minimum(z, CLIP_INPUT, out=z)


def draw(p: np.ndarray, u: float) -> int:
    """The action of probabilities ``p`` at the uniform draw ``u``: the first whose running
    sum exceeds ``u`` (the last if rounding leaves the sum below it). The same sums, added
    left to right, as np.cumsum and searchsorted(side="right"), at a fifth of their cost on
    seven actions."""
    total = 0.0
    for i, q in enumerate(p.tolist()):
        total += q
        if total > u:
            return i
    return len(p) - 1


@dataclass(frozen=True)
class RolloutTask:
    """Episodes for a worker: the policy as it stands, its input scaling and the seeds."""

    recipe: object  # builds the environment (vslearn.stages.train.EnvRecipe)
    policy: tuple  # the policy net's parameters
    mean: np.ndarray
    scale: np.ndarray
    seeds: tuple  # (world seed, action seed, scenario) per episode
    greedy: bool
    keys: tuple
    dims: tuple
    settings: PPOSettings
    shaping: float


@dataclass
class Episode:
    inputs: np.ndarray  # (T, size), raw (unscaled)
    actions: np.ndarray
    logp: np.ndarray
    rewards: np.ndarray  # the task's plus the shaping
    truncated: bool  # cut at the time limit: the value of the last inputs is bootstrapped
    last: np.ndarray  # the inputs after the last step
    success: bool
    task_return: float
    scenario: str


def play_episodes(task: RolloutTask) -> list[Episode]:
    """Play ``task.seeds`` (a top-level function: it runs on the workers)."""
    with single_threaded_blas():
        return _play(task)


def _play(task: RolloutTask) -> list[Episode]:
    from vslearn.rl.parallel_runs import _env

    env = _env(task.recipe)
    spec = task_module(env.role)
    # shaping reads the camera's outputs: an environment without them learns unshaped
    potential = (
        module_potential(env.role, spec.name, env.models, task.shaping)
        if hasattr(env, "outputs")
        else None
    )
    inputs = StateInputs(list(task.keys), list(task.dims), task.settings.max_age)
    gamma = float(task.settings.gamma)
    params = list(task.policy)
    estimators = getattr(env, "estimators", None)
    out = []
    modules = role_modules(env.role)
    for world_seed, action_seed, scenario in task.seeds:
        rng = np.random.default_rng(int(action_seed))
        states = env.reset(scenario, int(world_seed))
        # the task's own scenario pays the task module's reward, full play the robot's whole
        paid = (spec,) if scenario == spec.scenario else modules
        inputs.reset()
        phi = potential(env.outputs()) if potential else 0.0
        xs, acts, logps, rewards = [], [], [], []
        prev, events_so_far, task_return = None, [], 0.0
        while True:
            x = inputs(estimators, states, prev)
            z = scaled(x, task.mean, task.scale)
            p = softmax(logits(params, z[None])[0])
            a = int(np.argmax(p)) if task.greedy else draw(p, rng.random())
            step = env.step(a)
            events_so_far += step.events
            r = sum(m.reward(step.events) for m in paid)
            task_return += r
            terminal = step.done and not step.truncated
            phi_next = 0.0 if terminal or potential is None else potential(env.outputs())
            xs.append(x)
            acts.append(a)
            logps.append(float(np.log(p[a] + 1e-12)))
            rewards.append(r + gamma * phi_next - phi)
            phi, prev, states = phi_next, a, step.states
            if step.done:
                last = inputs(estimators, states, prev)
                out.append(
                    Episode(
                        np.array(xs),
                        np.array(acts, dtype=np.int64),
                        np.array(logps),
                        np.array(rewards),
                        bool(step.truncated),
                        last,
                        bool(spec.succeeded(events_so_far)),
                        task_return,
                        scenario,
                    )
                )
                break
    return out


def _quiet(n: int = 1) -> None:
    """An ``advance`` that shows nothing."""


def _seed_int(*words: int) -> int:
    return int(np.random.SeedSequence([int(w) for w in words]).generate_state(1)[0])


def episode_seeds(
    seed: int, stream: int, batch: int, n: int, scenario: str, full_play: float = 0.0
) -> list[tuple[int, int, str]]:
    """(world seed, action seed, scenario) of the ``n`` episodes of batch ``batch`` of a
    stream: ``scenario``, or full play (pass_shoot) for a share ``full_play`` of them, each
    by a draw of its own."""
    out = []
    for i in range(n):
        full = full_play > 0 and _seed_int(seed, stream, batch, i, 2) / 2.0**32 < full_play
        out.append(
            (
                _seed_int(seed, stream, batch, i, 0),
                _seed_int(seed, stream, batch, i, 1),
                COMPOSITE_SCENARIO if full else scenario,
            )
        )
    return out


@dataclass
class PPOState:
    """Everything a run carries from one update to the next (a checkpoint holds it)."""

    policy: list[np.ndarray]
    value: list[np.ndarray]
    opt_policy: Adam
    opt_value: Adam
    norm: Normaliser
    updates: int = 0
    episodes: int = 0
    steps: int = 0
    full_play: int = 0  # of the episodes, those in full play
    frozen: int = 0  # the policy net learns from this update on (a warm start's critic first)
    rows: list[dict] = field(default_factory=list)
    evals: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0

    @classmethod
    def start(cls, seed: int, size: int, settings: PPOSettings) -> PPOState:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1417]))
        h = int(settings.hidden)
        policy = init_mlp(rng, [size, h, h, N_ACTIONS], 0.01)
        value = init_mlp(rng, [size, h, h, 1], 1.0)
        return cls(
            policy,
            value,
            Adam(policy, settings.lr, settings.max_grad_norm),
            Adam(value, settings.value_lr, settings.max_grad_norm),
            Normaliser(size),
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = {f"policy{i}": p for i, p in enumerate(self.policy)}
        out.update({f"value{i}": p for i, p in enumerate(self.value)})
        out.update({f"opt_policy_{k}": v for k, v in self.opt_policy.state().items()})
        out.update({f"opt_value_{k}": v for k, v in self.opt_value.state().items()})
        out.update(
            norm_count=np.array(self.norm.count), norm_mean=self.norm.mean, norm_m2=self.norm.m2
        )
        return out

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        self.policy = [np.array(arrays[f"policy{i}"]) for i in range(len(self.policy))]
        self.value = [np.array(arrays[f"value{i}"]) for i in range(len(self.value))]
        for name, opt in (("opt_policy_", self.opt_policy), ("opt_value_", self.opt_value)):
            opt.load({k[len(name) :]: v for k, v in arrays.items() if k.startswith(name)})
        self.norm.count = float(arrays["norm_count"])
        self.norm.mean, self.norm.m2 = np.array(arrays["norm_mean"]), np.array(arrays["norm_m2"])

    def counters(self) -> dict:
        return {
            "updates": self.updates,
            "episodes": self.episodes,
            "steps": self.steps,
            "full_play": self.full_play,
            "frozen": self.frozen,
            "rows": self.rows,
            "evals": self.evals,
            "wall_time_s": self.wall_time_s,
        }

    def load_counters(self, data: dict) -> None:
        for key in self.counters():
            setattr(self, key, data[key])


def advantages(ep: Episode, value: list[np.ndarray], mean, scale, gamma: float, lam: float):
    """(scaled inputs, GAE advantages, returns) of one episode under the value net."""
    z = scaled(ep.inputs, mean, scale)
    v = forward(value, z)[0][:, 0]
    v_last = 0.0
    if ep.truncated:
        v_last = float(forward(value, scaled(ep.last[None], mean, scale))[0][0, 0])
    v_next = np.append(v[1:], v_last)
    delta = ep.rewards + gamma * v_next - v
    adv = np.empty_like(delta)
    g = 0.0
    for t in range(len(delta) - 1, -1, -1):
        g = delta[t] + gamma * lam * g
        adv[t] = g
    return z, adv, adv + v


def update(
    state: PPOState, episodes: list[Episode], mean, scale, settings: PPOSettings, rng
) -> None:
    """One PPO update on a batch of episodes (inputs scaled as they were played); before
    update ``state.frozen`` the value net alone."""
    learn_policy = state.updates >= state.frozen
    parts = [
        advantages(ep, state.value, mean, scale, settings.gamma, settings.lam) for ep in episodes
    ]
    Z = np.concatenate([p[0] for p in parts])
    adv = np.concatenate([p[1] for p in parts])
    ret = np.concatenate([p[2] for p in parts])
    A = np.concatenate([ep.actions for ep in episodes])
    logp_old = np.concatenate([ep.logp for ep in episodes])
    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    n, size = len(Z), int(settings.minibatch)
    lo, hi = 1.0 - settings.clip, 1.0 + settings.clip
    for _ in range(int(settings.epochs)):
        order = rng.permutation(n)
        for start in range(0, n, size):
            idx = order[start : start + size]
            z, a, m = Z[idx], A[idx], len(idx)
            out, acts = forward(state.policy, z)
            p = softmax(out)
            logp = np.log(p[np.arange(m), a] + 1e-12)
            ratio = np.exp(logp - logp_old[idx])
            ad = adv[idx]
            # the clipped objective's gradient is zero where the clip binds
            bound = ((ratio > hi) & (ad > 0)) | ((ratio < lo) & (ad < 0))
            d_logp = np.where(bound, 0.0, -ratio * ad) / m
            g = -p * d_logp[:, None]
            g[np.arange(m), a] += d_logp
            logp_all = np.log(p + 1e-12)
            entropy = -(p * logp_all).sum(axis=1, keepdims=True)
            g += settings.entropy * p * (logp_all + entropy) / m  # minus the entropy bonus
            if learn_policy:
                state.opt_policy.step(state.policy, backward(state.policy, acts, g))
            v, vacts = forward(state.value, z)
            gv = (v[:, 0] - ret[idx])[:, None] / m
            state.opt_value.step(state.value, backward(state.value, vacts, gv))


def train_ppo(
    executor,
    recipe,
    config,
    keys: list[str],
    dims: list[int],
    state: PPOState,
    *,
    checkpoint=None,
    every: int = 0,
    stop_after: int | None = None,
    advance=lambda n=1: None,
    seed: int | None = None,
    until: int | None = None,
) -> PPOState:
    """Updates until ``until`` (default ``config.episodes``) learning episodes are played
    (``state`` may be a resumed one), its episodes and updates drawn from ``seed`` (default
    ``config.seed``; the greedy evaluations always play the episodes of ``config.seed``, so
    that candidates compare on the same starts); ``checkpoint(state)`` every ``every``
    updates; ``stop_after`` episodes stop the run as if interrupted."""
    settings: PPOSettings = config.ppo
    seed = int(config.seed if seed is None else seed)
    until = int(config.episodes if until is None else until)
    batch = int(settings.batch_episodes)
    workers = max(1, int(getattr(executor, "workers", 1) or 1))
    shaping = float(config.schedule.shaping or 0.0)
    spec = dict(
        keys=tuple(keys), dims=tuple(dims), settings=settings, shaping=shaping, recipe=recipe
    )
    scenario = task_module(config.role).scenario
    full_play = float(settings.full_play)
    eval_seeds = episode_seeds(config.seed, _EVAL, 0, int(settings.eval_episodes), scenario)

    def play(seeds, greedy, mean, scale, label):
        chunks = [tuple(seeds[i::workers]) for i in range(workers) if seeds[i::workers]]
        tasks = [
            RolloutTask(
                policy=tuple(state.policy), mean=mean, scale=scale, seeds=c, greedy=greedy, **spec
            )
            for c in chunks
        ]
        # no bar of the map's own: the run's bar counts the episodes (one line an update in a
        # batch log would bury it)
        results = executor.map(
            play_episodes,
            tasks,
            label,
            unit="episodes",
            sizes=[len(c) for c in chunks],
            advance=_quiet,
        )
        # back in the order of the seeds, whatever the chunks
        played: list = [None] * len(seeds)
        for w, result in enumerate(results):
            for j, ep in enumerate(result):
                played[w + j * len(chunks)] = ep
        return played

    while state.episodes < until:
        if stop_after is not None and state.episodes >= stop_after:
            break
        t0 = time.perf_counter()
        n = min(batch, until - state.episodes)
        mean, scale = state.norm.mean.copy(), state.norm.scale()
        episodes = play(
            episode_seeds(seed, _TRAIN, state.updates, n, scenario, full_play),
            False,
            mean,
            scale,
            "ppo rollouts",
        )
        state.norm.update(np.concatenate([ep.inputs for ep in episodes]))
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED, state.updates]))
        # the nets are small: BLAS threads only add synchronisation (0.16 s an update on one
        # thread against 0.29-2.0 s on two, on a loaded 2-core machine)
        with single_threaded_blas():
            update(state, episodes, mean, scale, settings, rng)
        for ep in episodes:
            state.episodes += 1
            state.steps += len(ep.actions)
            state.full_play += ep.scenario == COMPOSITE_SCENARIO
            state.rows.append(
                {
                    "phase": "ppo",
                    "episode": state.episodes,
                    "phase_episode": state.episodes,
                    "return": ep.task_return,
                    "success": ep.success,
                    "steps": int(len(ep.actions)),
                }
            )
        state.updates += 1
        advance(n)
        done = state.episodes >= until
        if eval_seeds and (state.updates % int(settings.eval_every) == 0 or done):
            greedy = play(
                eval_seeds,
                True,
                state.norm.mean.copy(),
                state.norm.scale(),
                "ppo greedy evaluation",
            )
            greedy_steps = int(sum(len(ep.actions) for ep in greedy))
            state.steps += greedy_steps
            state.evals.append(
                {
                    "phase": "ppo",
                    "phase_episode": state.episodes,
                    "run": 0,
                    "success_rate": float(np.mean([ep.success for ep in greedy])),
                    "steps": greedy_steps,
                }
            )
        state.wall_time_s += time.perf_counter() - t0
        if checkpoint is not None and every and state.updates % every == 0 and not done:
            checkpoint(state)
    return state


def candidate_seed(seed: int, k: int) -> int:
    """Candidate k's seed: candidate 0 is the run of ``seed`` itself."""
    return int(seed) if k == 0 else _seed_int(seed, 0xCA4D, k)


def probe_episodes(config) -> int:
    """Episodes each candidate plays before the choice: ``probe`` of the run's, in whole
    updates (so that the candidate that goes on plays exactly its run alone); 0 with one."""
    settings: PPOSettings = config.ppo
    if int(settings.candidates) <= 1:
        return 0
    batch = int(settings.batch_episodes)
    updates = -(-int(np.ceil(float(settings.probe) * int(config.episodes))) // batch)
    return min(int(config.episodes), max(1, updates) * batch)


@dataclass
class PPORun:
    """A run's candidates (each a :class:`PPOState` from its own seed) and the one chosen to
    go on; a checkpoint holds it whole."""

    candidates: list[PPOState]
    chosen: int | None = None
    scores: list[float] = field(default_factory=list)  # greedy success at each probe's end

    @classmethod
    def start(cls, seed: int, size: int, settings: PPOSettings, warm=None) -> PPORun:
        """Fresh candidates, or (``warm``: a :class:`~vslearn.rl.net_policy.NetPolicy`)
        candidates that go on from its policy net and input moments, each with a fresh value
        net that learns alone for ``critic_warmup`` updates first."""
        k = int(settings.candidates)
        states = [PPOState.start(candidate_seed(seed, i), size, settings) for i in range(k)]
        if warm is not None:
            count = float(warm.meta.get("training", {}).get("steps", 0)) or 1.0
            for st in states:
                st.policy = [np.array(p, dtype=np.float64) for p in warm.params]
                st.opt_policy = Adam(st.policy, settings.lr, settings.max_grad_norm)
                st.norm.count, st.norm.mean = count, np.array(warm.mean, dtype=np.float64)
                st.norm.m2 = (np.asarray(warm.scale) - 1e-6) ** 2 * count
                st.frozen = int(settings.critic_warmup)
        return cls(states, 0 if k == 1 else None)

    @property
    def state(self) -> PPOState:
        """The chosen candidate (candidate 0 before the choice)."""
        return self.candidates[self.chosen or 0]

    @property
    def episodes(self) -> int:  # every learning episode played, the candidates' probes too
        return sum(c.episodes for c in self.candidates)

    @property
    def updates(self) -> int:
        return sum(c.updates for c in self.candidates)

    @property
    def steps(self) -> int:
        return sum(c.steps for c in self.candidates)

    @property
    def wall_time_s(self) -> float:
        return sum(c.wall_time_s for c in self.candidates)

    def arrays(self) -> dict[str, np.ndarray]:
        return {
            f"c{i}_{k}": v for i, c in enumerate(self.candidates) for k, v in c.arrays().items()
        }

    def load_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        for i, c in enumerate(self.candidates):
            prefix = f"c{i}_"
            c.load_arrays({k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)})

    def counters(self) -> dict:
        return {
            "chosen": self.chosen,
            "scores": self.scores,
            "candidates": [c.counters() for c in self.candidates],
        }

    def load_counters(self, data: dict) -> None:
        if len(data["candidates"]) != len(self.candidates):
            raise ValueError("another number of candidates")
        self.chosen, self.scores = data["chosen"], list(data["scores"])
        for c, d in zip(self.candidates, data["candidates"], strict=True):
            c.load_counters(d)


def train_run(executor, recipe, config, keys, dims, run: PPORun, **kw) -> PPORun:
    """A run with candidates: each plays :func:`probe_episodes`, the one with the best greedy
    success there (the first of equals) goes on to ``config.episodes``: worth it where a
    seed's take-off comes before the probe (at lr 3e-4, not at 1e-3: docs/learning.md); the
    losers' probes cost (candidates - 1) x probe episodes.
    ``kw``: :func:`train_ppo`'s keywords; ``stop_after`` counts every episode of the run."""
    stop_after = kw.pop("stop_after", None)
    checkpoint = kw.pop("checkpoint", None)
    save = None if checkpoint is None else (lambda _state: checkpoint(run))

    def left() -> int | None:
        return None if stop_after is None else max(0, stop_after - run.episodes)

    def go(k: int, until: int) -> bool:
        """Candidate k up to ``until`` episodes; False when stopped before."""
        c = run.candidates[k]
        budget = left()
        train_ppo(
            executor, recipe, config, keys, dims, c, checkpoint=save,
            stop_after=None if budget is None else c.episodes + budget,
            seed=candidate_seed(config.seed, k), until=until, **kw,
        )  # fmt: skip
        return c.episodes >= until

    if run.chosen is None:
        probe = probe_episodes(config)
        for k in range(len(run.candidates)):
            if not go(k, probe):
                return run
        run.scores = [float(c.evals[-1]["success_rate"]) for c in run.candidates]
        run.chosen = int(np.argmax(run.scores))
    go(run.chosen, int(config.episodes))
    return run
