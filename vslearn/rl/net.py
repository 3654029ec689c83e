"""A small multilayer perceptron in numpy, with its gradient and Adam: what ``--learner ppo``
learns. Two tanh hidden layers are enough for a robot's state of a few dozen numbers, and
numpy keeps the policy free of a deep-learning framework at training and at play.

Parameters are a flat list ``[W0, b0, W1, b1, W2, b2]`` (``Wi``: inputs x outputs), so a
policy.npz stores them as they are and the optimiser walks them in one loop.
"""

from __future__ import annotations

import numpy as np


def init_mlp(rng: np.random.Generator, sizes: list[int], last_gain: float) -> list[np.ndarray]:
    """Orthogonal weights (gain sqrt 2 on the hidden layers, ``last_gain`` on the output:
    0.01 makes a policy start near uniform), zero biases: the usual start of PPO's nets."""
    params: list[np.ndarray] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        gain = np.sqrt(2.0) if i < len(sizes) - 2 else last_gain
        q, r = np.linalg.qr(rng.standard_normal((max(a, b), min(a, b))))
        q = q * np.sign(np.diag(r))  # a uniform draw over the orthogonal matrices
        w = q if a >= b else q.T
        params += [np.ascontiguousarray(w[:a, :b]) * gain, np.zeros(b)]
    return params


def forward(params: list[np.ndarray], x: np.ndarray, keep: bool = True) -> tuple[np.ndarray, tuple]:
    """(outputs, what :func:`backward` needs) for a batch of rows ``x``; with ``keep`` False
    nothing is kept (play, every step). Each layer's sum and tanh are done in place on the
    product's own array, which nothing else holds."""
    acts = [x]
    h = x
    last = len(params) - 2
    for i in range(0, len(params), 2):
        h = h @ params[i]
        h += params[i + 1]
        if i < last:
            np.tanh(h, out=h)
            if keep:
                acts.append(h)
    return h, tuple(acts) if keep else ()


def logits(params: list[np.ndarray], x: np.ndarray) -> np.ndarray:
    """The outputs of :func:`forward` alone, for play."""
    return forward(params, x, keep=False)[0]


def backward(params: list[np.ndarray], acts: tuple, grad_out: np.ndarray) -> list[np.ndarray]:
    """The gradient of every parameter, given the gradient of the outputs."""
    grads: list[np.ndarray] = [np.empty(0)] * len(params)
    g = grad_out
    for layer in range(len(params) // 2 - 1, -1, -1):
        a = acts[layer]
        grads[2 * layer] = a.T @ g
        grads[2 * layer + 1] = g.sum(axis=0)
        if layer:
            g = (g @ params[2 * layer].T) * (1.0 - a * a)
    return grads


def softmax(z: np.ndarray) -> np.ndarray:
    if z.ndim == 1:  # one row, as play asks every step: the same sums without the axis
        e = np.exp(z - z.max())
        e /= e.sum()
        return e
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


class Adam:
    """Adam (Kingma and Ba 2015) with the gradient's global norm clipped, as PPO uses it."""

    def __init__(self, params: list[np.ndarray], lr: float, max_norm: float):
        self.lr, self.max_norm = float(lr), float(max_norm)
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, params: list[np.ndarray], grads: list[np.ndarray]) -> None:
        norm = float(np.sqrt(sum(float((g * g).sum()) for g in grads)))
        scale = self.max_norm / norm if norm > self.max_norm else 1.0
        self.t += 1
        c1, c2 = 1.0 - 0.9**self.t, 1.0 - 0.999**self.t
        for p, g, m, v in zip(params, grads, self.m, self.v, strict=True):
            g = g * scale
            m *= 0.9
            m += 0.1 * g
            v *= 0.999
            v += 0.001 * g * g
            p -= self.lr * (m / c1) / (np.sqrt(v / c2) + 1e-8)

    def state(self) -> dict[str, np.ndarray]:
        out = {f"m{i}": m for i, m in enumerate(self.m)}
        out.update({f"v{i}": v for i, v in enumerate(self.v)})
        out["t"] = np.array(self.t)
        return out

    def load(self, state: dict[str, np.ndarray]) -> None:
        self.m = [np.array(state[f"m{i}"]) for i in range(len(self.m))]
        self.v = [np.array(state[f"v{i}"]) for i in range(len(self.v))]
        self.t = int(state["t"])
