"""Labels of a map's transitions from the pixel IDM (models/pair_net.py, trained by
train/pair_net.py on the robot's walks): which move relates two views of one camera.

The paper labels human demonstrations with an IDM trained on the robot's own random walks
(their executed actions are exact). The pair IDM labels each human transition from each camera's
two views, the cameras voting by summed log-probabilities; the pairs it is sure of, where an
independent labeller (flow) agrees, join the walks for a second round of training
(studies/RESULTS.md has the label accuracies).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ...models.pair_net import CLASSES, PairNet, pair_tensor


def unchanged_views(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) cosine of the mean-centred pixels of each (N, H, W, 3) view pair: near 1 when the view
    did not change (a blocked or slipped move)."""
    x = a.astype(np.float32).reshape(len(a), -1, 3)
    y = b.astype(np.float32).reshape(len(b), -1, 3)
    x = (x - x.mean(axis=1, keepdims=True)).reshape(len(a), -1)
    y = (y - y.mean(axis=1, keepdims=True)).reshape(len(b), -1)
    return (x * y).sum(1) / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1) + 1e-6)


@torch.no_grad()
def predict_moves(net: PairNet, views_a: np.ndarray, views_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E,) Action ints and probabilities for (E, C, ...) view pairs; cameras vote by summed log-probabilities."""
    E, C = views_a.shape[:2]
    fa, fb = views_a.reshape(E * C, *views_a.shape[2:]), views_b.reshape(E * C, *views_b.shape[2:])
    logp = np.zeros((E, len(CLASSES)))
    for s in range(0, E * C, 4096):
        out = torch.log_softmax(net(pair_tensor(fa[s : s + 4096], fb[s : s + 4096])), dim=1).numpy()
        np.add.at(logp, np.arange(s, s + len(out)) // C, out)
    p = np.exp(logp - logp.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    best = p.argmax(1)
    return np.array([int(CLASSES[k]) for k in best], dtype=np.int64), p[np.arange(E), best]


def transition_views(
    table: object, pairs: Sequence[tuple[int, int]], cameras: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """(E, C, H, W, 3) views of each (step a, step b) pair's two steps."""
    a = np.stack([np.stack([table.image(i, c) for c in cameras]) for i, _ in pairs])  # type: ignore[attr-defined]
    b = np.stack([np.stack([table.image(j, c) for c in cameras]) for _, j in pairs])  # type: ignore[attr-defined]
    return a, b
