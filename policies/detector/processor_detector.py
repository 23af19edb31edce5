"""Images and labels in and out of the detector: image scaling, CenterNet targets, peak decoding."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

STRIDE = 4  # output cells per input pixel, each way


def image_batch(value, expected_hw: tuple[int, int]) -> torch.Tensor:
    """(B, 3, H, W) floats in [0, 1] from uint8 HxWx3 images, or from LeRobot's float (3, H, W)."""
    image = torch.as_tensor(np.asarray(value) if not torch.is_tensor(value) else value)
    if image.dtype == torch.uint8:
        image = image.float() / 255
        if image.shape[-1] == 3:
            image = image.movedim(-1, -3)
    if image.ndim == 3:
        image = image[None]
    if tuple(image.shape[-2:]) != tuple(expected_hw) or image.shape[-3] != 3:
        raise ValueError(
            f"detector was trained on {expected_hw[0]}x{expected_hw[1]} RGB images, "
            f"got shape {tuple(image.shape)}"
        )
    return image.float()


def augment(
    images: torch.Tensor, labels: torch.Tensor, flip: float, jitter: float, colour: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Training-time augmentation of (B, 3, H, W) images in [0, 1] and their (B, slots*5) labels:
    horizontal flips (boxes mirrored) and photometric jitter, so the detector does not learn one
    light. Colour jitter stays small: colour is what tells most classes apart."""
    batch = images.shape[0]
    flipped = torch.rand(batch) < flip
    images = torch.where(flipped[:, None, None, None], images.flip(-1), images)
    labels = labels.reshape(batch, -1, 5).clone()
    mirrored = torch.stack([1 - labels[..., 4], 1 - labels[..., 2]], -1)
    real = (labels[..., 0] > 0) & flipped[:, None]
    labels[..., 2] = torch.where(real, mirrored[..., 0], labels[..., 2])
    labels[..., 4] = torch.where(real, mirrored[..., 1], labels[..., 4])

    def uniform(spread: float, *shape: int) -> torch.Tensor:
        return 1 + spread * (2 * torch.rand(batch, *shape) - 1)

    mean = images.mean((1, 2, 3), keepdim=True)
    images = (images - mean) * uniform(jitter, 1, 1, 1) + mean * uniform(jitter, 1, 1, 1)
    images = images * uniform(colour, 3, 1, 1)
    return images.clamp(0, 1), labels.reshape(batch, -1)


def heatmap_targets(labels: torch.Tensor, num_classes: int, out_hw: tuple[int, int]):
    """CenterNet targets from (B, slots*5) labels: Gaussian heatmaps (B, C, h, w), and per slot the
    centre cell index, box size (h, w), sub-cell offset and a mask of real objects."""
    batch = labels.shape[0]
    labels = labels.reshape(batch, -1, 5)
    h, w = out_hw
    heat = torch.zeros(batch, num_classes, h, w)
    cls = labels[..., 0].round().long()
    ymin, xmin, ymax, xmax = labels[..., 1], labels[..., 2], labels[..., 3], labels[..., 4]
    cy, cx = (ymin + ymax) / 2 * h, (xmin + xmax) / 2 * w
    iy, ix = cy.floor().clamp(0, h - 1).long(), cx.floor().clamp(0, w - 1).long()
    mask = cls > 0
    sigma = (torch.stack([(ymax - ymin) * h, (xmax - xmin) * w], -1).min(-1).values / 6).clamp_min(0.7)
    ys, xs = torch.arange(h).view(1, h, 1), torch.arange(w).view(1, 1, w)
    for b, s in mask.nonzero().tolist():
        g = torch.exp(-((ys - cy[b, s]) ** 2 + (xs - cx[b, s]) ** 2) / (2 * sigma[b, s] ** 2))[0]
        channel = cls[b, s] - 1
        heat[b, channel] = torch.maximum(heat[b, channel], g)
        heat[b, channel, iy[b, s], ix[b, s]] = 1.0
    size = torch.stack([ymax - ymin, xmax - xmin], -1)
    offset = torch.stack([cy - iy, cx - ix], -1)
    return heat, iy * w + ix, size, offset, mask


def focal_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss, per object."""
    prob = torch.sigmoid(logits).clamp(1e-4, 1 - 1e-4)
    positive = target.eq(1).float()
    pos = -(torch.log(prob) * (1 - prob) ** 2 * positive).sum()
    neg = -(torch.log(1 - prob) * prob**2 * (1 - target) ** 4 * (1 - positive)).sum()
    return (pos + neg) / positive.sum().clamp_min(1)


def peaks(heat_logits: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The k highest local maxima over all classes: (scores, class index, cell index), each (B, k)."""
    prob = torch.sigmoid(heat_logits)
    keep = prob == F.max_pool2d(prob, 3, stride=1, padding=1)
    batch, classes, h, w = prob.shape
    flat = (prob * keep).reshape(batch, -1)
    scores, index = flat.topk(min(k, flat.shape[1]), dim=1)
    return scores, index // (h * w), index % (h * w)
