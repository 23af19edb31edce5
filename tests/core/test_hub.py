"""Publishing and pulling datasets end to end, against the local Hub server in `hub_server.py`.

The suite runs offline (HF_HUB_OFFLINE=1); these tests swap huggingface_hub's HTTP backend for
one that reaches 127.0.0.1 only, so the real Hub cannot be contacted even by a stray default.
"""

from __future__ import annotations

import shutil
import socket
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import requests
from hub_server import HubServer
from huggingface_hub import HfApi, configure_http_backend
from huggingface_hub import constants as hub_constants
from lerobot.utils import constants as lerobot_constants
from requests.adapters import HTTPAdapter

from mmhub.datasets import DatasetError, resolve_dataset
from mmhub.datasets.hub import publish_dataset, pull_dataset
from mmhub.datasets.validation import dataset_info

REPO = "mmhub-test/mountaincar"
PAYLOAD = ("meta", "data", "videos")


class LoopbackOnly(HTTPAdapter):
    def send(self, request, *args, **kwargs):
        if urlsplit(request.url).hostname != "127.0.0.1":
            raise requests.ConnectionError(f"test guard: {request.url} is not the local hub")
        return super().send(request, *args, **kwargs)


def loopback_session() -> requests.Session:
    session = requests.Session()
    session.mount("http://", LoopbackOnly())
    session.mount("https://", LoopbackOnly())
    return session


@pytest.fixture(scope="module", autouse=True)
def online(tmp_path_factory):
    """Loopback-only HTTP, a dummy token, and Hub/LeRobot caches in a temporary folder."""
    cache = tmp_path_factory.mktemp("caches")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HF_TOKEN", "hf_test_token")
        mp.setattr(hub_constants, "HF_HUB_CACHE", str(cache / "hub"))
        mp.setattr(lerobot_constants, "HF_LEROBOT_HOME", cache / "lerobot")
        configure_http_backend(loopback_session)
        try:
            yield
        finally:
            configure_http_backend()  # back to the default (offline) sessions


@pytest.fixture(scope="module")
def hub(tmp_path_factory):
    with HubServer(tmp_path_factory.mktemp("hub-storage")) as server:
        yield server


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from mmhub.collect import collect

    return collect("mountaincar", 2, tmp_path_factory.mktemp("hub-ds") / "ds", workers=1, progress=False)


def payload(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for d in PAYLOAD
        for p in sorted((root / d).rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def published(dataset, hub, tmp_path_factory) -> tuple[Path, str]:
    """The dataset plus recorder scratch files, published once; (local copy, URL)."""
    root = tmp_path_factory.mktemp("publish") / "ds"
    shutil.copytree(dataset, root)
    (root / "images" / "overview").mkdir(parents=True)
    (root / "images" / "overview" / "frame-000000.png").write_bytes(b"png")
    (root / "meta" / "info.json.tmp").write_text("{}")
    (root / ".mmhub").mkdir(exist_ok=True)
    (root / ".mmhub" / "notes.txt").write_text("recorder state")
    return root, publish_dataset(root, REPO, endpoint=hub.url)


@pytest.fixture(scope="module")
def pulled(published, hub, tmp_path_factory) -> Path:
    return pull_dataset(REPO, endpoint=hub.url, cache_dir=tmp_path_factory.mktemp("pull") / "ds")


def test_publish_then_pull_gives_the_same_files_and_a_card(dataset, published, pulled, hub):
    root, url = published
    assert url == f"{hub.url}/datasets/{REPO}"
    remote = hub.files(REPO, "v3.0")
    assert remote == hub.files(REPO, "main")  # the tag is on the finished upload
    assert not [p for p in remote if p.startswith((".mmhub/", "images/")) or p.endswith(".tmp")]
    assert payload(pulled) == payload(dataset)
    assert payload(pulled).keys() == {p for p in remote if p.startswith(PAYLOAD)}
    card = (pulled / "README.md").read_text()
    info = dataset_info(dataset)
    assert card.startswith("---\nlicense: apache-2.0\n")
    assert f"| {info['fps']} | {info['episodes']} | {info['frames']} | {info['tasks']} |" in card
    for key, feature in info["features"].items():
        assert f"| `{key}` | {feature['dtype']} | {tuple(feature['shape'])} |" in card
    assert f'LeRobotDataset("{REPO}"' in card and "**behaviour**" in card
    assert "$" not in card  # every placeholder was filled


def test_pulled_dataset_opens_with_stock_lerobot(dataset, pulled):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    stock = LeRobotDataset(REPO, root=pulled, video_backend="pyav")
    original = LeRobotDataset("local/ds", root=dataset, video_backend="pyav")
    assert len(stock) == len(original) == dataset_info(dataset)["frames"]
    item, expected = stock[len(stock) - 1], original[len(original) - 1]
    assert isinstance(item["task"], str) and item["task"] == expected["task"]
    assert item["observation.state"].tolist() == expected["observation.state"].tolist()
    assert item["observation.images.overview"].shape == (3, 96, 144)


def test_resolve_dataset_pulls_a_repo_id_into_the_lerobot_cache(dataset, published, hub):
    root = resolve_dataset(REPO, endpoint=hub.url)
    assert root == lerobot_constants.HF_LEROBOT_HOME / REPO
    assert payload(root) == payload(dataset)


def test_a_damaged_dataset_is_refused_before_anything_is_sent(dataset, hub, tmp_path):
    damaged = tmp_path / "ds"
    shutil.copytree(dataset, damaged)
    for path in (damaged / "data").rglob("*.parquet"):
        path.unlink()
    sent = len(hub.requests)
    with pytest.raises(ValueError, match="(?s)refusing to publish.*unreadable parquet"):
        publish_dataset(damaged, "mmhub-test/damaged", endpoint=hub.url)
    assert len(hub.requests) == sent


def test_pull_errors_name_the_repo_and_the_endpoint(hub, tmp_path):
    with pytest.raises(DatasetError, match=f"mmhub-test/unknown from {hub.url}: no such dataset"):
        pull_dataset("mmhub-test/unknown", endpoint=hub.url, cache_dir=tmp_path / "a")
    HfApi(endpoint=hub.url).create_repo("mmhub-test/untagged", repo_type="dataset")
    with pytest.raises(DatasetError, match="mmhub-test/untagged .*no revision 'v3.0'"):
        pull_dataset("mmhub-test/untagged", endpoint=hub.url, cache_dir=tmp_path / "b")
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        closed = f"http://127.0.0.1:{s.getsockname()[1]}"
    with pytest.raises(DatasetError, match=f"cannot pull {REPO} from {closed}"):
        pull_dataset(REPO, endpoint=closed, cache_dir=tmp_path / "c")


def test_offline_pull_reuses_the_local_copy(pulled, hub, tmp_path, monkeypatch):
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", True)
    configure_http_backend()  # huggingface_hub's own offline sessions
    try:
        assert pull_dataset(REPO, endpoint=hub.url, cache_dir=pulled) == pulled
        with pytest.raises(DatasetError, match=f"cannot pull {REPO} from {hub.url}: .*offline"):
            pull_dataset(REPO, endpoint=hub.url, cache_dir=tmp_path / "new")
    finally:
        configure_http_backend(loopback_session)


def test_invalid_repo_ids_are_refused(dataset, hub):
    sent = len(hub.requests)
    for bad in ("mountaincar", "a/b/c", "org/", "/name", "org/na me", "org/na--me"):
        with pytest.raises(ValueError, match="(?i)repo.id"):
            publish_dataset(dataset, bad, endpoint=hub.url)
        with pytest.raises(ValueError, match="(?i)repo.id"):
            pull_dataset(bad, endpoint=hub.url)
    assert len(hub.requests) == sent


def test_private_publish_to_an_existing_public_repo_is_refused(published, hub):
    with pytest.raises(ValueError, match="public"):
        publish_dataset(published[0], REPO, endpoint=hub.url, private=True)


def test_cli_publish_and_republish_mirrors_the_dataset(dataset, hub, tmp_path, capsys):
    from mmhub.cli import main

    repo = "mmhub-test/cli"
    stale = tmp_path / "ds"
    shutil.copytree(dataset, stale)
    (stale / "meta" / "stale.json").write_text("{}")
    assert main(["publish", str(stale), "--repo-id", repo, "--endpoint", hub.url]) == 0
    assert f"dataset published to {hub.url}/datasets/{repo}" in capsys.readouterr().out
    first = hub.files(repo, "v3.0")
    assert "meta/stale.json" in first
    # publishing again moves the tag to the new upload, which no longer has the stale file
    assert main(["publish", str(dataset), "--repo-id", repo, "--endpoint", hub.url]) == 0
    second = hub.files(repo, "v3.0")
    assert "meta/stale.json" not in second and second == hub.files(repo, "main")
    assert {p: second[p] for p in payload(dataset)} == payload(dataset)
    assert main(["publish", str(dataset), "--repo-id", "no-org", "--endpoint", hub.url]) == 2
    assert "invalid repo id" in capsys.readouterr().err
