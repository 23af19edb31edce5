import numpy as np
import pytest
import torch
from mmhub.policies.detector.configuration_detector import IMAGE, LABELS, DetectorConfig, class_names
from mmhub.policies.detector.evaluation_detector import average_precision, iou
from mmhub.policies.detector.modeling_detector import DetectorPolicy
from mmhub.policies.detector.processor_detector import augment, heatmap_targets, peaks

from mmhub.policy import load_policy

H, W = 48, 64
COLOURS = {1: (1.0, 0.0, 0.0), 2: (0.0, 0.0, 1.0)}


def scenes(n: int, rng: np.random.Generator):
    """Images with one red (class 1) and one blue (class 2) square on grey, and their labels."""
    images = np.full((n, 3, H, W), 0.5, np.float32)
    labels = np.zeros((n, 30), np.float32)
    for i in range(n):
        for slot, cls in enumerate((1, 2)):
            size = 12
            y = rng.integers(0, H - size) if slot == 0 else rng.integers(0, H - size)
            x = rng.integers(0, W // 2 - size) + slot * W // 2
            images[i, :, y : y + size, x : x + size] = np.array(COLOURS[cls])[:, None, None]
            labels[i, 5 * slot : 5 * slot + 5] = (cls, y / H, x / W, (y + size) / H, (x + size) / W)
    return torch.from_numpy(images), torch.from_numpy(labels)


def small_detector(**overrides) -> DetectorPolicy:
    torch.manual_seed(0)
    config = DetectorConfig(
        feature_shapes={IMAGE: [3, H, W], LABELS: [30]},
        num_classes=2,
        channels=[8, 16, 16],
        feature_dim=16,
        head_dim=16,
        **overrides,
    )
    return DetectorPolicy(config)


def test_heatmap_targets_put_a_peak_at_each_object_centre():
    labels = torch.zeros(1, 30)
    labels[0, :5] = torch.tensor([2, 0.25, 0.5, 0.5, 0.75])  # centre (0.375, 0.625)
    heat, cells, size, offset, mask = heatmap_targets(labels, 2, (12, 16))
    assert mask.tolist() == [[True, False, False, False, False, False]]
    assert heat[0, 1].max() == 1 and heat[0, 0].max() == 0
    assert int(cells[0, 0]) == int(0.375 * 12) * 16 + int(0.625 * 16)
    torch.testing.assert_close(size[0, 0], torch.tensor([0.25, 0.25]))
    scores, classes, where = peaks(torch.logit(heat.clamp(1e-4, 1 - 1e-4)), 1)
    assert int(classes[0, 0]) == 1 and int(where[0, 0]) == int(cells[0, 0])


def test_augmentation_mirrors_boxes_with_the_image_and_leaves_empty_slots_alone():
    images, labels = scenes(4, np.random.default_rng(0))
    same_images, same_labels = augment(images, labels, flip=0.0, jitter=0.0, colour=0.0)
    torch.testing.assert_close(same_images, images)
    torch.testing.assert_close(same_labels, labels)
    flipped, mirrored = augment(images, labels, flip=1.0, jitter=0.0, colour=0.0)
    torch.testing.assert_close(flipped, images.flip(-1))
    boxes, new = labels.reshape(4, 6, 5), mirrored.reshape(4, 6, 5)
    torch.testing.assert_close(new[:, :2, 2], 1 - boxes[:, :2, 4])
    torch.testing.assert_close(new[:, :2, 4], 1 - boxes[:, :2, 2])
    torch.testing.assert_close(new[:, 2:], boxes[:, 2:])  # padding slots stay zero
    # the red square is still red where its mirrored box says it is
    y0, x0, y1, x1 = (new[0, 0, 1:] * torch.tensor([H, W, H, W])).round().long().tolist()
    assert flipped[0, 0, y0:y1, x0:x1].min() == 1 and flipped[0, 2, y0:y1, x0:x1].max() == 0
    jittered, _ = augment(images, labels, flip=0.0, jitter=0.3, colour=0.08)
    assert not torch.equal(jittered, images) and 0 <= jittered.min() and jittered.max() <= 1


def test_iou_and_average_precision():
    a = np.array([[0, 0, 1, 1]], float)
    assert iou(a, np.array([[0, 0, 1, 1], [0.5, 0, 1, 1], [2, 2, 3, 3]], float)).round(3).tolist() == [
        [1.0, 0.5, 0.0]
    ]
    assert average_precision(np.array([0.9, 0.8]), np.array([1.0, 1.0]), 2) == 1.0
    assert average_precision(np.array([0.9, 0.8]), np.array([0.0, 1.0]), 2) == pytest.approx(0.25)


def test_a_few_hundred_steps_learn_to_find_the_squares_and_a_round_trip_keeps_it(tmp_path):
    rng = np.random.default_rng(0)
    images, labels = scenes(64, rng)
    policy = small_detector()
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        rows = torch.as_tensor(rng.choice(64, 16, replace=False))
        policy.train()
        loss = policy({IMAGE: images[rows], LABELS: labels[rows]})["loss"]
        first = first if first is not None else loss.item()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert loss.item() < 0.3 * first
    test_images, test_labels = scenes(8, np.random.default_rng(1))
    found = policy.detect(test_images, top_k=2)
    for b in range(8):
        truth = test_labels[b].reshape(6, 5)[:2]
        for cls in (1, 2):
            hit = found["classes"][b] == cls
            assert hit.any(), (b, cls)
            box = found["boxes"][b][hit][0].numpy()
            assert iou(box[None], truth[cls - 1 : cls, 1:].numpy())[0, 0] > 0.5
    assert found["features"].shape == (8, 2, 16)
    policy.save_pretrained(tmp_path)
    loaded = load_policy(tmp_path)
    again = loaded.detect(test_images, top_k=2)
    for key in found:
        torch.testing.assert_close(again[key], found[key])
    prediction = loaded.predict(
        {IMAGE: (test_images[0].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)}
    )
    assert prediction.mean.shape == (6, 5)


def test_an_image_of_another_size_is_refused():
    policy = small_detector()
    with pytest.raises(ValueError, match=f"trained on {H}x{W} RGB images, got shape"):
        policy.detect(torch.zeros(1, 3, H + 8, W))


def test_a_describe_dataset_gets_the_describe_label_set():
    config = DetectorConfig().with_overrides(DetectorConfig.suite_defaults["describe"])
    assert (config.classes, config.num_classes, config.slots) == ("describe", 10, 5)
    assert class_names("describe", 10)[0] == "cup" and class_names("tabletop", 23)[-1] == "blue_cup"
    assert class_names("describe", 11)[-1] == "class 11"
