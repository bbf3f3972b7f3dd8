"""Detection metrics as the paper reports them (and as `../shared/tools/score_cli_suite.py` scores):
precision, recall, F1 and IoU of the binary change mask per view, averaged over the views whose
ground truth is not empty; label accuracy over ground-truth pixels found as changed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class MaskScores:
    precision: float
    recall: float
    f1: float
    iou: float


def mask_scores(pred: np.ndarray, truth: np.ndarray) -> MaskScores:
    """Scores of a predicted bool mask [H, W] against the ground truth [H, W]."""
    tp = int(np.logical_and(pred, truth).sum())
    fp = int(np.logical_and(pred, ~truth).sum())
    fn = int(np.logical_and(~pred, truth).sum())
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * p * r / (p + r) if p + r else 0.0
    iou = tp / (tp + fp + fn) if tp + fp + fn else 0.0
    return MaskScores(p, r, f1, iou)


@dataclass
class BatchScores:
    precision: float
    recall: float
    f1: float
    iou: float
    label_accuracy: float  # NaN when no changed pixel was found
    false_positive_rate: float  # predicted pixels outside the ground truth / pixels outside it
    views: int  # views with a non-empty ground truth

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


def batch_scores(
    pred_add: list[np.ndarray], pred_rem: list[np.ndarray], gt_add: list[np.ndarray], gt_rem: list[np.ndarray]
) -> BatchScores:
    """Mean scores over the views of a batch (all lists: one bool [H, W] per view, same order)."""
    per, ok, total, fp, neg = [], 0, 0, 0, 0
    for pa, pr, ga, gr in zip(pred_add, pred_rem, gt_add, gt_rem, strict=True):
        g = ga | gr
        fp += int(((pa | pr) & ~g).sum())
        neg += int((~g).sum())
        if not g.any():
            continue
        s = mask_scores(pa | pr, g)
        per.append((s.precision, s.recall, s.f1, s.iou))
        only_a, only_r = ga & ~gr, gr & ~ga
        ok += int((only_a & pa & ~pr).sum() + (only_r & pr & ~pa).sum())
        total += int((only_a & (pa | pr)).sum() + (only_r & (pa | pr)).sum())
    m = np.mean(per, axis=0) if per else np.zeros(4)
    label_accuracy = ok / total if total else float("nan")
    fpr = fp / neg if neg else 0.0
    return BatchScores(float(m[0]), float(m[1]), float(m[2]), float(m[3]), label_accuracy, fpr, len(per))


def object_label_accuracy(owners: list[np.ndarray], labels: dict[int, str], gt_add: list[np.ndarray],
                          gt_rem: list[np.ndarray]) -> tuple[int, int]:  # fmt: skip
    """Direction labels per change object: (correct, judged).

    An object is judged when its pixels (`owners`: per view an int [H, W] map of object ids, -1 for
    none) overlap the ground truth; its label is correct when more of them lie in the ground truth
    of that direction than of the other. `labels`: object id -> 'addition' | 'removal'.
    """
    hits: dict[int, list[int]] = {i: [0, 0] for i in labels}
    for owner, ga, gr in zip(owners, gt_add, gt_rem, strict=True):
        for i in labels:
            mine = owner == i
            hits[i][0] += int((mine & ga & ~gr).sum())
            hits[i][1] += int((mine & gr & ~ga).sum())
    judged = [i for i, (a, r) in hits.items() if a + r > 0]
    correct = sum(1 for i in judged if (hits[i][0] > hits[i][1]) == (labels[i] == "addition"))
    return correct, len(judged)
