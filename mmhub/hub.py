"""Publishing mmhub datasets to a Hugging Face Hub, pulling them back, and their dataset cards.

A published repo holds the LeRobot dataset as recorded (`meta/`, `data/`, `videos/`), a dataset
card as `README.md` and the tag `v3.0` (LeRobot's CODEBASE_VERSION) on the commit that finished
the upload, which is the revision stock `LeRobotDataset(repo_id)` asks for. Pulls go to
`$HF_LEROBOT_HOME/<repo_id>` (LeRobot's own cache; set HF_LEROBOT_HOME to move it) unless
`cache_dir` is given. Offline (HF_HUB_OFFLINE=1 or no route to the Hub), a pull returns the copy
already in that folder if there is one.
"""

from __future__ import annotations

import importlib.resources
import string
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import requests
from huggingface_hub import HfApi, snapshot_download
from huggingface_hub import constants as hub_constants
from huggingface_hub.errors import HfHubHTTPError, RepositoryNotFoundError, RevisionNotFoundError
from huggingface_hub.utils import validate_repo_id
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDatasetMetadata
from lerobot.utils import constants as lerobot_constants

from mmhub.datasets import REPO_ID, DatasetError
from mmhub.inspect import dataset_info, validate_dataset
from mmhub.recorder import WORK_DIR, interrupted_write, read_episode_info, read_suite_info
from mmhub.schema import LEROBOT_DEFAULT_KEYS, VISUAL_DTYPES

# the recorder's private state and LeRobot's temporary frames are not part of a dataset
IGNORE_PATTERNS = [f"{WORK_DIR}/**", "images/**", "*.tmp"]
# what a dataset owns on the Hub: remote files there that the local dataset lacks are deleted
PAYLOAD_PATTERNS = ["meta/**", "data/**", "videos/**"]
SUMMARY_MAX_VALUES = 10  # episode metadata keys with more distinct values are not summarised
STATS_DIMS = 4  # dimensions of each statistic shown in the card


def _check_repo_id(repo_id: str) -> None:
    if not REPO_ID.fullmatch(str(repo_id)):
        raise ValueError(f"invalid repo id {repo_id!r}: expected ORG/NAME, e.g. my-lab/mountaincar")
    validate_repo_id(repo_id)  # the Hub's remaining rules ("--", "..", length); a ValueError too


def _endpoint(endpoint: str | None) -> str:
    return endpoint or hub_constants.ENDPOINT


def publish_dataset(
    root: str | Path,
    repo_id: str,
    endpoint: str | None = None,
    token: str | None = None,
    private: bool = False,
) -> str:
    """Push the dataset at `root` with its card to `repo_id` and tag it; return the dataset's URL.

    Nothing is sent when the repo id is invalid or the dataset is damaged (ValueError).
    """
    root = Path(root)
    _check_repo_id(repo_id)
    problems = validate_dataset(root)
    if not problems and interrupted_write(root) is not None:
        # a journal means a recording may be writing to it right now: publish a settled dataset
        problems.append(
            f"{root}: an unfinished episode left files behind; run `mmhub validate --repair` on it first"
        )
    if problems:
        raise ValueError(f"refusing to publish {root}, it is damaged:\n  " + "\n  ".join(problems))
    card = render_card(root, repo_id=repo_id)  # before any upload, so a card error sends nothing
    api = HfApi(endpoint=endpoint, token=token)
    try:
        with _default_endpoint(endpoint):
            url = api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
            if private and not api.repo_info(repo_id, repo_type="dataset").private:
                # create_repo(exist_ok=True) keeps an existing repo's visibility
                raise ValueError(f"{repo_id} exists and is public; refusing a private publish")
            api.upload_folder(
                repo_id=repo_id,
                repo_type="dataset",
                folder_path=root,
                ignore_patterns=IGNORE_PATTERNS,
                delete_patterns=PAYLOAD_PATTERNS,
                commit_message=f"Upload {root.name} with mmhub",
            )
            commit = api.upload_file(
                repo_id=repo_id,
                repo_type="dataset",
                path_or_fileobj=card.encode(),
                path_in_repo="README.md",
                commit_message="Dataset card",
            )
            _tag(api, repo_id, commit.oid)
    except requests.RequestException as error:  # HfHubHTTPError and connection errors alike
        raise DatasetError(f"cannot publish {repo_id} to {_endpoint(endpoint)}: {error}") from error
    return str(url)


@contextmanager
def _default_endpoint(endpoint: str | None) -> Iterator[None]:
    """Make `endpoint` huggingface_hub's default while committing to it.

    huggingface_hub 0.35.3 parses every commit URL against its default endpoint only, so a commit
    to any other Hub raises ValueError after it landed (fixed upstream, huggingface_hub#3679).
    """
    saved = hub_constants.ENDPOINT
    if endpoint:
        hub_constants.ENDPOINT = endpoint.rstrip("/")
    try:
        yield
    finally:
        hub_constants.ENDPOINT = saved


def _tag(api: HfApi, repo_id: str, revision: str) -> None:
    """Point CODEBASE_VERSION at `revision`, moving it on a re-publish (as LeRobot's push does)."""
    try:
        api.create_tag(repo_id, tag=CODEBASE_VERSION, revision=revision, repo_type="dataset")
    except HfHubHTTPError as error:
        if error.response is None or error.response.status_code != 409:
            raise
        api.delete_tag(repo_id, tag=CODEBASE_VERSION, repo_type="dataset")
        api.create_tag(repo_id, tag=CODEBASE_VERSION, revision=revision, repo_type="dataset")


def pull_dataset(
    repo_id: str,
    endpoint: str | None = None,
    cache_dir: str | Path | None = None,
    revision: str | None = None,
) -> Path:
    """Download dataset `repo_id` (at tag CODEBASE_VERSION unless `revision`); return its folder."""
    _check_repo_id(repo_id)
    revision = revision or CODEBASE_VERSION
    # looked up at call time, so a changed HF_LEROBOT_HOME constant (tests, embedding) is honoured
    local = Path(cache_dir) if cache_dir else lerobot_constants.HF_LEROBOT_HOME / repo_id
    where = f"{repo_id} from {_endpoint(endpoint)}"
    try:
        path = snapshot_download(
            repo_id, repo_type="dataset", revision=revision, local_dir=local, endpoint=endpoint
        )
    except RepositoryNotFoundError as error:
        raise DatasetError(f"cannot pull {where}: no such dataset (or it is private)") from error
    except RevisionNotFoundError as error:
        raise DatasetError(
            f"cannot pull {where}: it has no revision {revision!r}; `mmhub publish` tags {CODEBASE_VERSION}"
        ) from error
    except requests.RequestException as error:  # unreachable endpoint, offline mode, HTTP errors
        reason = error.__cause__ or error  # snapshot_download wraps the connection error
        raise DatasetError(f"cannot pull {where}: {reason}") from error
    path = Path(path)
    if not (path / "meta" / "info.json").exists():
        raise DatasetError(f"{where} is not a LeRobot dataset: meta/info.json is missing")
    return path


def render_card(root: str | Path, repo_id: str | None = None) -> str:
    """The dataset card of `root`: its suite's template filled with the dataset's numbers."""
    root = Path(root)
    suite = read_suite_info(root)["suite"]
    template = importlib.resources.files("mmhub.dataset_cards") / f"{suite}.md"
    if not template.is_file():
        raise FileNotFoundError(f"suite {suite!r} has no dataset card: add dataset_cards/{suite}.md")
    info = dataset_info(root)
    meta = LeRobotDatasetMetadata(f"local/{root.name}", root=root)
    values = {
        "repo_id": repo_id or f"local/{root.name}",
        "suite": suite,
        "fps": info["fps"],
        "episodes": info["episodes"],
        "frames": info["frames"],
        "tasks": info["tasks"],
        "codebase_version": info["codebase_version"],
        "features_table": _features_table(meta.features),
        "stats_table": _stats_table(meta.features, meta.stats or {}),
        "episode_summary": _episode_summary(read_episode_info(root)),
    }
    try:
        return string.Template(template.read_text()).substitute(values)
    except (KeyError, ValueError) as error:  # a typo in a template must not publish a broken card
        raise ValueError(f"dataset_cards/{suite}.md: bad placeholder {error}") from error


def _features_table(features: dict[str, dict[str, Any]]) -> str:
    rows = ["| feature | dtype | shape | names |", "|---|---|---|---|"]
    for key, feature in features.items():
        names = ", ".join(map(str, feature.get("names") or []))
        rows.append(f"| `{key}` | {feature['dtype']} | {tuple(feature['shape'])} | {names} |")
    return "\n".join(rows)


def _summarise(values: Any) -> str:
    flat = [float(v) for v in _flatten(values)]
    shown = ", ".join(f"{v:.4g}" for v in flat[:STATS_DIMS])
    return shown + (f", … ({len(flat)} dims)" if len(flat) > STATS_DIMS else "")


def _flatten(values: Any) -> list[Any]:
    if hasattr(values, "tolist"):
        values = values.tolist()
    if isinstance(values, list | tuple):
        return [v for item in values for v in _flatten(item)]
    return [values]


def _stats_table(features: dict[str, dict[str, Any]], stats: dict[str, dict[str, Any]]) -> str:
    rows = ["| feature | mean | std | min | max |", "|---|---|---|---|---|"]
    for key, feature in features.items():
        # images are summarised by their videos; LeRobot's bookkeeping columns say nothing
        if feature["dtype"] in VISUAL_DTYPES or key in LEROBOT_DEFAULT_KEYS or key not in stats:
            continue
        cells = " | ".join(_summarise(stats[key][s]) for s in ("mean", "std", "min", "max"))
        rows.append(f"| `{key}` | {cells} |")
    return "\n".join(rows)


def _episode_summary(episodes: list[dict[str, Any]]) -> str:
    """Counts of each value of the categorical per-episode metadata (class, success, ...)."""
    lines = []
    for key in sorted({k for e in episodes for k in e} - {"episode_index", "suite"}):
        values = [e.get(key) for e in episodes]
        # numbers (seeds, amplitudes) are not categories; bools are
        if not all(isinstance(v, str | bool) for v in values):
            continue
        counts = Counter(str(v).lower() if isinstance(v, bool) else v for v in values)
        if len(counts) <= SUMMARY_MAX_VALUES:
            lines.append(f"- **{key}**: " + ", ".join(f"{v}: {n}" for v, n in sorted(counts.items())))
    return "\n".join(lines) if lines else "(no per-episode metadata)"
