import atexit
import os
import shutil
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a stray Hub lookup fails at once instead of retrying
os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("WANDB_MODE", "disabled")
if "MMHUB_CACHE" not in os.environ:  # decoded frames of the tests' datasets: not the user's cache
    os.environ["MMHUB_CACHE"] = tempfile.mkdtemp(prefix="mmhub-test-cache-")
    atexit.register(shutil.rmtree, os.environ["MMHUB_CACHE"], True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mmhub.schema import Feature, SuiteSchema  # noqa: E402

# Every modality of the schema, small: what a dual-UR5e suite records per frame.
ALL_MODALITIES = SuiteSchema(
    suite="all_modalities",
    fps=20,
    features=(
        Feature("observation.state", "float32", (14,), tuple(f"q{i}" for i in range(14))),
        Feature("observation.joints", "float32", (14,), tuple(f"j{i}" for i in range(14))),
        Feature("observation.tcp", "float32", (14,), tuple(f"tcp{i}" for i in range(14))),
        Feature("observation.wrench", "float32", (12,), tuple(f"w{i}" for i in range(12))),
        Feature("observation.tactile", "float32", (58,), tuple(f"t{i}" for i in range(58))),
        Feature("observation.environment_state", "float32", (7,), tuple(f"o{i}" for i in range(7))),
        Feature("observation.images.agentview", "video", (32, 48, 3)),
        Feature("observation.images.wrist_left", "image", (16, 16, 3)),
        Feature("action", "float32", (14,), tuple(f"a{i}" for i in range(14))),
        Feature("annotation.phase", "float32", (1,), ("phase",)),
        Feature("annotation.target_index", "int64", (1,), ("target",)),
    ),
)


def make_frame(schema: SuiteSchema, rng: np.random.Generator, task: str = "insert the bracket") -> dict:
    frame = {"task": task}
    for feature in schema.features:
        if feature.is_visual:
            frame[feature.name] = rng.integers(0, 256, feature.shape, dtype=np.uint8)
        elif feature.dtype == "int64":
            frame[feature.name] = rng.integers(0, 5, feature.shape).astype(np.int64)
        else:
            frame[feature.name] = rng.standard_normal(feature.shape).astype(np.float32)
    return frame


def file_bytes(root) -> dict[str, bytes]:
    """Every file under `root` by its relative path: two folders are the same when these are equal."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def frame_factory():
    return make_frame


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """Factory of expert datasets: `recorded(suite, episodes, **options)` collects once per session
    (one worker, seed 0) and hands every later caller the same folder; treat it as read-only."""
    from mmhub.collect import collect

    cache = {}

    def make(suite: str, episodes: int, **options):
        key = (suite, episodes, tuple(sorted(options.items())))
        if key not in cache:
            root = tmp_path_factory.mktemp(suite) / "ds"
            cache[key] = collect(suite, episodes, root, workers=1, options=options, progress=False)
        return cache[key]

    return make


@pytest.fixture(scope="session")
def mountaincar_dataset(recorded):
    """Four recorded mountaincar episodes (seed 0: intended middle, middle, top, bottom)."""
    return recorded("mountaincar", 4)


@pytest.fixture
def one_torch_thread():
    """Small tensors: one thread is several times faster than two contending for a busy machine."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
