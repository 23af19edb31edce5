"""Publishing mmhub datasets to a Hugging Face Hub, pulling them back, and resolving a path or repo id.

A published repo holds the LeRobot dataset as recorded (`meta/`, `data/`, `videos/`), a dataset
card as `README.md` and the tag `v3.0` (LeRobot's CODEBASE_VERSION) on the commit that finished
the upload, which is the revision stock `LeRobotDataset(repo_id)` asks for. Pulls go to
`$HF_LEROBOT_HOME/<repo_id>` (LeRobot's own cache; set HF_LEROBOT_HOME to move it) unless
`cache_dir` is given. Offline (HF_HUB_OFFLINE=1 or no route to the Hub), a pull returns the copy
already in that folder if there is one.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import requests
from huggingface_hub import HfApi, snapshot_download
from huggingface_hub import constants as hub_constants
from huggingface_hub.errors import (
    HfHubHTTPError,
    OfflineModeIsEnabled,
    RepositoryNotFoundError,
    RevisionNotFoundError,
)
from huggingface_hub.utils import validate_repo_id
from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION
from lerobot.utils import constants as lerobot_constants

from mmhub.datasets.card import render_card
from mmhub.datasets.format import (
    REPO_ID,
    WORK_DIR,
    DatasetError,
    local_dataset,
    previous_dir,
    unfinished_write,
)
from mmhub.datasets.validation import validate_dataset

# the recorder's private state and LeRobot's temporary frames are not part of a dataset
IGNORE_PATTERNS = [f"{WORK_DIR}/**", "images/**", "*.tmp"]
# what a dataset owns on the Hub: remote files there that the local dataset lacks are deleted
PAYLOAD_PATTERNS = ["meta/**", "data/**", "videos/**"]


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
    leftover = unfinished_write(root)
    if not problems and leftover is not None:
        # a recording may be committing to it right now: publish a settled dataset
        problems.append(
            f"{leftover} holds an episode being written (or one a crash left); let the recording finish, "
            "or run `mmhub validate --repair` on it first"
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
    except OfflineModeIsEnabled as error:  # a ConnectionError, not a requests exception
        raise DatasetError(
            f"cannot publish {repo_id} to {_endpoint(endpoint)}: HF_HUB_OFFLINE is set; unset it to publish"
        ) from error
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
    except (requests.RequestException, OfflineModeIsEnabled) as error:  # unreachable, offline, HTTP errors
        reason = error.__cause__ or error  # snapshot_download wraps the connection error
        raise DatasetError(f"cannot pull {where}: {reason}") from error
    path = Path(path)
    if not (path / "meta" / "info.json").exists():
        raise DatasetError(f"{where} is not a LeRobot dataset: meta/info.json is missing")
    return path


def resolve_dataset(source: str | Path, endpoint: str | None = None) -> Path:
    """A local dataset folder for `source`: a path as it is, or a Hub repo id pulled to the cache."""
    path = Path(source).expanduser()
    if path.exists() or previous_dir(path).exists():  # the latter: a commit stopped between renames
        return local_dataset(path)
    org = str(source).split("/")[0]
    if REPO_ID.fullmatch(str(source)) and not Path(org).exists():  # `data/ds` with a local data/ is a path
        return pull_dataset(str(source), endpoint=endpoint)
    raise DatasetError(f"dataset {source!r} not found: no such folder, and not an ORG/NAME repo id")
