"""Offline evaluation of the detector on held-out frames: per-class accuracy at IoU >= 0.5 (an object
counts as found when a detection above the score threshold with its class overlaps it that much),
average precision per class at IoU 0.5 (all-point interpolation) and its mean over the classes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmhub.datasets.loading import iterate_batches

from .configuration_detector import IMAGE, LABELS

IOU = 0.5


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of boxes a (N, 4) against b (M, 4), (ymin, xmin, ymax, xmax)."""
    lo = np.maximum(a[:, None, :2], b[None, :, :2])
    hi = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=-1)
    area = lambda x: np.prod(x[:, 2:] - x[:, :2], axis=-1)  # noqa: E731
    return inter / (area(a)[:, None] + area(b)[None, :] - inter + 1e-9)


def average_precision(scores: np.ndarray, hits: np.ndarray, positives: int) -> float:
    if positives == 0:
        return float("nan")
    order = np.argsort(-scores)
    tp = np.cumsum(hits[order])
    precision = tp / np.arange(1, len(tp) + 1)
    recall = tp / positives
    # all-point interpolation: precision made monotone, summed over the recall steps
    precision = np.maximum.accumulate(precision[::-1])[::-1] if len(precision) else precision
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float((precision * steps).sum())


@dataclass
class Matches:
    """Per class: objects found with their class, objects present, and every detection's (score,
    hit); what the metrics are computed from, so that test sets can be pooled without detecting twice."""

    found: np.ndarray
    total: np.ndarray
    ranked: list[list[tuple[float, bool]]]

    @classmethod
    def pooled(cls, parts: list[Matches]) -> Matches:
        return cls(
            sum(p.found for p in parts),
            sum(p.total for p in parts),
            [sum(ranks, []) for ranks in zip(*(p.ranked for p in parts), strict=True)],
        )


def match_detections(policy, dataset) -> Matches:
    """Detect on every frame of `dataset` and match greedily by score against its labels."""
    classes = policy.config.num_classes
    found, total = np.zeros(classes), np.zeros(classes)
    ranked: list[list[tuple[float, bool]]] = [[] for _ in range(classes)]
    for batch in iterate_batches(dataset, 64, shuffle=False, seed=0):
        out = {k: v.numpy() for k, v in policy.detect(batch[IMAGE]).items()}
        labels = batch[LABELS].numpy().reshape(len(batch["index"]), -1, 5)
        for b in range(len(labels)):
            truth = labels[b][labels[b][:, 0] > 0]
            used = np.zeros(len(truth), bool)
            overlaps = (
                iou(out["boxes"][b], truth[:, 1:]) if len(truth) else np.zeros((len(out["boxes"][b]), 0))
            )
            for d in np.argsort(-out["scores"][b]):  # greedy by score, each object matched once
                cls = int(out["classes"][b][d])
                candidates = [t for t in range(len(truth)) if not used[t] and int(truth[t, 0]) == cls]
                best = max(candidates, key=lambda t: overlaps[d, t], default=None)
                hit = best is not None and overlaps[d, best] >= IOU
                if hit:
                    used[best] = True
                    if out["scores"][b][d] >= policy.config.score_threshold:
                        found[cls - 1] += 1
                ranked[cls - 1].append((float(out["scores"][b][d]), bool(hit)))
            for t in truth:
                total[int(t[0]) - 1] += 1
    return Matches(found, total, ranked)


def summarize(matches: Matches) -> dict:
    """Per-class accuracy and AP@0.5, and their summary over all objects."""
    found, total = matches.found, matches.total
    ap = np.array(
        [
            average_precision(np.array([s for s, _ in r]), np.array([h for _, h in r], float), int(n))
            for r, n in zip(matches.ranked, total, strict=True)
        ]
    )
    present = total > 0
    summary = {
        "objects": float(total.sum()),
        "found_with_class": float(found.sum() / max(total.sum(), 1)),
        "mAP50": float(np.nanmean(ap[present])) if present.any() else 0.0,
    }
    return {
        "summary": summary,
        "ap": ap,
        "accuracy": np.where(present, found / np.maximum(total, 1), np.nan),
        "count": total,
    }


def detection_metrics(policy, dataset) -> dict:
    """Per-class accuracy and AP@0.5 over the frames of `dataset`."""
    return summarize(match_detections(policy, dataset))


def report_detections(policy, dataset, report, out: Path) -> None:
    """Per-class table and one held-out frame with its detections drawn."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from mmhub.reports import Table

    from .configuration_detector import class_names

    metrics = detection_metrics(policy, dataset)
    names = class_names(policy.config.classes, policy.config.num_classes)
    rows = [
        [c + 1, names[c], int(metrics["count"][c]), metrics["accuracy"][c], metrics["ap"][c]]
        for c in range(policy.config.num_classes)
        if metrics["count"][c]
    ]
    s = metrics["summary"]
    rows.append(["all", "", int(s["objects"]), s["found_with_class"], s["mAP50"]])
    report.metrics["detection"] = s
    report.tables.append(
        Table(
            "Detection on held-out frames (IoU >= 0.5)",
            ["id", "class", "objects", "found with class", "AP@0.5"],
            rows,
        )
    )
    if not len(dataset):
        return
    batch = dataset.get_batch(np.array([0]))
    image = batch[IMAGE][0].permute(1, 2, 0).numpy()
    found = {k: v[0].numpy() for k, v in policy.detect(batch[IMAGE]).items()}
    figure, axis = plt.subplots(figsize=(8, 4.5))
    axis.imshow(image)
    h, w = image.shape[:2]
    for cls, score, (y0, x0, y1, x1) in zip(found["classes"], found["scores"], found["boxes"], strict=True):
        if score < policy.config.score_threshold:
            continue
        axis.add_patch(
            Rectangle((x0 * w, y0 * h), (x1 - x0) * w, (y1 - y0) * h, fill=False, color="white", lw=1)
        )
        axis.text(x0 * w, y0 * h - 1, f"{names[int(cls) - 1]} {score:.2f}", color="white", fontsize=6)
    axis.axis("off")
    report.add_figure(
        out, "detections.png", "Detections above the score threshold on a held-out frame", figure
    )
