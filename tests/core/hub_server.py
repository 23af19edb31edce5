"""A small Hugging Face Hub-compatible HTTP server for tests, on 127.0.0.1 only.

It speaks the routes huggingface_hub 0.35.3 calls to create a repo, commit files (preupload answers
"regular", so file contents come base64-inline in the NDJSON commit; no LFS, no Xet), tag a
revision, list a tree (for upload_folder's delete_patterns) and download a snapshot (repo info,
file HEAD/GET). Repos are git-like: immutable commits of path -> blob, branches (only `main`,
made with the repo) and tags. Everything lives under one folder, and `HubServer.files` and
`HubServer.requests` let a test see what was uploaded and asked.

    with HubServer(tmp_path) as hub:
        HfApi(endpoint=hub.url, token="test").create_repo("org/name", repo_type="dataset")
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

import yaml

REPO_TYPES = ("model", "dataset", "space")
_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
_REPO = rf"(?P<org>{_NAME})/(?P<name>{_NAME})"
_API_REPO = rf"^/api/(?P<rtype>models|datasets|spaces)/{_REPO}"
_RESOLVE = rf"^/(?:(?P<rtype>datasets|spaces)/)?{_REPO}/resolve/(?P<rev>[^/]+)/(?P<path>.+)$"
ROUTES = [  # (method, pattern, handler name); revisions and paths arrive percent-quoted
    ("POST", r"^/api/repos/create$", "create_repo"),
    ("POST", r"^/api/validate-yaml$", "validate_yaml"),
    ("GET", rf"{_API_REPO}(?:/revision/(?P<rev>[^/]+))?$", "repo_info"),
    ("GET", rf"{_API_REPO}/tree/(?P<rev>[^/]+)(?:/(?P<path>.+))?$", "tree"),
    ("POST", rf"{_API_REPO}/preupload/(?P<rev>[^/]+)$", "preupload"),
    ("POST", rf"{_API_REPO}/commit/(?P<rev>[^/]+)$", "commit"),
    ("POST", rf"{_API_REPO}/tag/(?P<rev>[^/]+)$", "create_tag"),
    ("DELETE", rf"{_API_REPO}/tag/(?P<tag>[^/]+)$", "delete_tag"),
    ("GET", _RESOLVE, "resolve"),
    ("HEAD", _RESOLVE, "resolve"),
]
GITATTRIBUTES = b"*.parquet filter=lfs diff=lfs merge=lfs -text\n*.mp4 filter=lfs diff=lfs merge=lfs -text\n"


def git_blob_sha(content: bytes) -> str:
    """Git's blob id, which the Hub uses as the oid and ETag of regular files."""
    return hashlib.sha1(b"blob %d\0" % len(content) + content).hexdigest()


class HubError(Exception):
    """An error response; `code` becomes X-Error-Code, which huggingface_hub maps to its errors."""

    def __init__(self, status: int, message: str, code: str | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.code = status, message, code


class Repo:
    """One repo on disk: repo.json (visibility, refs), commits/<sha>.json, blobs/<git sha>."""

    def __init__(self, folder: Path, repo_type: str, repo_id: str) -> None:
        self.folder, self.repo_type, self.repo_id = folder, repo_type, repo_id

    @property
    def state(self) -> dict[str, Any]:
        return json.loads((self.folder / "repo.json").read_text())

    def _save_state(self, state: dict[str, Any]) -> None:
        tmp = self.folder / "repo.json.tmp"
        tmp.write_text(json.dumps(state, indent=1))
        # atomic, so concurrent readers never see half a file
        tmp.replace(self.folder / "repo.json")

    def create(self, private: bool) -> None:
        (self.folder / "commits").mkdir(parents=True)
        (self.folder / "blobs").mkdir()
        now = time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime())
        self._save_state({"private": private, "createdAt": now, "branches": {}, "tags": {}})
        # like the Hub, a new repo starts with one commit holding .gitattributes
        self.write_commit("main", "initial commit", {".gitattributes": GITATTRIBUTES}, [])

    def commit(self, sha: str) -> dict[str, Any]:
        return json.loads((self.folder / "commits" / f"{sha}.json").read_text())

    def resolve(self, revision: str) -> str:
        """The commit sha of a branch, a tag or a full commit sha."""
        state = self.state
        for refs in (state["branches"], state["tags"]):
            if revision in refs:
                return refs[revision]
        if (
            re.fullmatch(r"[0-9a-f]{40}", revision)
            and (self.folder / "commits" / f"{revision}.json").exists()
        ):
            return revision
        raise HubError(404, f"Invalid rev id: {revision}", "RevisionNotFound")

    def blob(self, sha: str) -> bytes:
        return (self.folder / "blobs" / sha).read_bytes()

    def write_commit(self, branch: str, summary: str, added: dict[str, bytes], deleted: list[str]) -> str:
        state = self.state
        parent = state["branches"].get(branch)
        files = dict(self.commit(parent)["files"]) if parent else {}
        for path in deleted:  # a trailing "/" deletes a folder
            for existing in [p for p in files if p == path or (path.endswith("/") and p.startswith(path))]:
                del files[existing]
        for path, content in added.items():
            sha = git_blob_sha(content)
            (self.folder / "blobs" / sha).write_bytes(content)
            files[path] = sha
        record = {"parent": parent, "summary": summary, "files": files, "time": time.time()}
        sha = hashlib.sha1(json.dumps(record, sort_keys=True).encode()).hexdigest()
        (self.folder / "commits" / f"{sha}.json").write_text(json.dumps(record, indent=1))
        state["branches"][branch] = sha
        self._save_state(state)
        return sha

    def set_tag(self, tag: str, sha: str | None) -> None:
        state = self.state
        if sha is None:
            state["tags"].pop(tag, None)
        else:
            state["tags"][tag] = sha
        self._save_state(state)


class HubServer:
    """The server, in a daemon thread; `url` is its endpoint, `requests` logs (method, path)."""

    def __init__(self, storage: str | Path) -> None:
        self.storage = Path(storage)
        self.storage.mkdir(parents=True, exist_ok=True)
        self.lock = threading.Lock()
        self.requests: list[tuple[str, str]] = []
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), _handler_for(self))
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="hub-server", daemon=True)

    def start(self) -> HubServer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self._thread.join()

    def __enter__(self) -> HubServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def repo(self, repo_type: str, repo_id: str, must_exist: bool = True) -> Repo:
        repo = Repo(self.storage / f"{repo_type}s" / repo_id, repo_type, repo_id)
        if must_exist and not (repo.folder / "repo.json").exists():
            raise HubError(404, "Repository not found", "RepoNotFound")
        return repo

    def files(self, repo_id: str, revision: str = "main", repo_type: str = "dataset") -> dict[str, bytes]:
        """Every file of a repo at `revision` (for assertions in tests)."""
        repo = self.repo(repo_type, repo_id)
        return {p: repo.blob(s) for p, s in repo.commit(repo.resolve(revision))["files"].items()}


def _handler_for(hub: HubServer) -> type[BaseHTTPRequestHandler]:
    class Handler(_Handler):
        server_hub = hub

    return Handler


class _Handler(BaseHTTPRequestHandler):
    # keep-alive, as requests' sessions expect; every reply carries a Content-Length
    protocol_version = "HTTP/1.1"
    server_hub: HubServer

    def log_message(self, format: str, *args: Any) -> None:
        pass  # keep test output quiet; `HubServer.requests` records what was asked

    def do_GET(self) -> None:
        self._dispatch("GET")

    def do_HEAD(self) -> None:
        self._dispatch("HEAD")

    def do_POST(self) -> None:
        self._dispatch("POST")

    def do_DELETE(self) -> None:
        self._dispatch("DELETE")

    # --- plumbing -------------------------------------------------------------------------

    def _dispatch(self, method: str) -> None:
        url = urlsplit(self.path)
        self.query = parse_qs(url.query)
        self.server_hub.requests.append((method, url.path))
        body = self.rfile.read(int(self.headers.get("Content-Length") or 0))
        try:
            for route_method, pattern, name in ROUTES:
                match = re.match(pattern, url.path)
                if route_method == method and match:
                    args = {k: unquote(v) for k, v in match.groupdict().items() if v is not None}
                    if method in ("GET", "HEAD"):
                        getattr(self, name)(body, **args)
                    else:
                        with self.server_hub.lock:  # writes are serialised, as refs would be
                            getattr(self, name)(body, **args)
                    return
            raise HubError(404, f"no route for {method} {url.path}")
        except HubError as error:
            self._send_json({"error": error.message}, error.status, error.code)
        except Exception as error:  # a server bug must reach the client as a 500, not a hang
            self._send_json({"error": f"{type(error).__name__}: {error}"}, 500)

    def _send(self, status: int, payload: bytes, headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.send_header("Content-Length", str(len(payload)))
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(payload)

    def _send_json(self, payload: Any, status: int = 200, error_code: str | None = None) -> None:
        headers = {"Content-Type": "application/json"}
        if error_code:
            headers["X-Error-Code"] = error_code
        self._send(status, json.dumps(payload).encode(), headers)

    def _require_token(self) -> None:
        if not self.headers.get("Authorization", "").startswith("Bearer "):
            raise HubError(401, "Invalid username or password.")

    def _repo(self, rtype: str | None, org: str, name: str) -> Repo:
        repo_type = (rtype or "models").removesuffix("s")
        repo = self.server_hub.repo(repo_type, f"{org}/{name}")
        if repo.state["private"] and "Authorization" not in self.headers:
            # the Hub hides private repos from anonymous callers
            raise HubError(404, "Repository not found", "RepoNotFound")
        return repo

    def _repo_url(self, repo: Repo) -> str:
        prefix = "" if repo.repo_type == "model" else f"{repo.repo_type}s/"
        return f"{self.server_hub.url}/{prefix}{repo.repo_id}"

    # --- routes ---------------------------------------------------------------------------

    def create_repo(self, body: bytes) -> None:
        self._require_token()
        request = json.loads(body)
        repo_type = request.get("type") or "model"
        if repo_type not in REPO_TYPES or not request.get("organization"):
            raise HubError(400, "expected a repo type and an organization")
        repo_id = f"{request['organization']}/{request['name']}"
        if not re.fullmatch(f"{_NAME}/{_NAME}", repo_id):
            raise HubError(400, f"invalid repo id {repo_id!r}")
        repo = self.server_hub.repo(repo_type, repo_id, must_exist=False)
        url = self._repo_url(repo)
        if (repo.folder / "repo.json").exists():
            self._send_json({"error": "You already created this repo", "url": url}, 409)
            return
        repo.create(private=bool(request.get("private")))
        self._send_json({"url": url, "name": repo_id})

    def validate_yaml(self, body: bytes) -> None:
        content = json.loads(body)["content"]
        match = re.match(r"^---\n(.*?)\n---\n", content, re.DOTALL)
        try:
            metadata = yaml.safe_load(match.group(1)) if match else {}
        except yaml.YAMLError as error:
            self._send_json({"errors": [{"message": f"invalid YAML: {error}"}]}, 400)
            return
        if not isinstance(metadata, dict):
            self._send_json({"errors": [{"message": "metadata must be a YAML mapping"}]}, 400)
            return
        warnings = [] if metadata else [{"message": "empty or missing yaml metadata in repo card"}]
        self._send_json({"errors": [], "warnings": warnings})

    def repo_info(self, body: bytes, rtype: str, org: str, name: str, rev: str = "main") -> None:
        repo = self._repo(rtype, org, name)
        state, sha = repo.state, repo.resolve(rev)
        commit = repo.commit(sha)
        with_blobs = self.query.get("blobs", [""])[0].lower() == "true"
        siblings = [
            {
                "rfilename": path,
                **({"blobId": blob, "size": len(repo.blob(blob))} if with_blobs else {}),
            }
            for path, blob in sorted(commit["files"].items())
        ]
        self._send_json(
            {
                "_id": hashlib.sha1(repo.repo_id.encode()).hexdigest()[:24],
                "id": repo.repo_id,
                "author": org,
                "sha": sha,
                "private": state["private"],
                "gated": False,
                "disabled": False,
                "createdAt": state["createdAt"],
                "lastModified": time.strftime("%Y-%m-%dT%H:%M:%S.000Z", time.gmtime(commit["time"])),
                "tags": [],
                "siblings": siblings,
                "xetEnabled": False,  # so uploads never take the Xet path
            }
        )

    def tree(self, body: bytes, rtype: str, org: str, name: str, rev: str, path: str = "") -> None:
        repo = self._repo(rtype, org, name)
        files = repo.commit(repo.resolve(rev))["files"]
        prefix = f"{path.strip('/')}/" if path.strip("/") else ""
        recursive = self.query.get("recursive", ["false"])[0].lower() == "true"
        entries: dict[str, dict[str, Any]] = {}
        for file, blob in sorted(files.items()):
            if not file.startswith(prefix):
                continue
            parts = file[len(prefix) :].split("/")
            # the folders on the way are entries too; without recursion only the first level
            for depth in range(1, len(parts) if recursive else min(len(parts), 2)):
                folder = prefix + "/".join(parts[:depth])
                oid = hashlib.sha1(folder.encode()).hexdigest()
                entries.setdefault(folder, {"type": "directory", "path": folder, "oid": oid})
            if recursive or len(parts) == 1:
                size = len(repo.blob(blob))
                entries[file] = {"type": "file", "path": file, "oid": blob, "size": size}
        if prefix and not entries:
            raise HubError(404, f"{path} not found at {rev}", "EntryNotFound")
        self._send_json(list(entries.values()))

    def preupload(self, body: bytes, rtype: str, org: str, name: str, rev: str) -> None:
        self._require_token()
        repo = self._repo(rtype, org, name)
        files = repo.commit(repo.resolve(rev))["files"]
        self._send_json(
            {
                "files": [
                    # the oid of an existing file lets the client skip files that did not change
                    {
                        "path": f["path"],
                        "uploadMode": "regular",
                        "shouldIgnore": False,
                        "oid": files.get(f["path"]),
                    }
                    for f in json.loads(body)["files"]
                ]
            }
        )

    def commit(self, body: bytes, rtype: str, org: str, name: str, rev: str) -> None:
        self._require_token()
        repo = self._repo(rtype, org, name)
        if self.query.get("create_pr"):
            raise HubError(400, "pull requests are not supported by this test server")
        if rev not in repo.state["branches"]:
            raise HubError(404, f"cannot commit to {rev!r}: not a branch", "RevisionNotFound")
        summary, added, deleted = "", {}, []
        for line in body.splitlines():
            if not line.strip():
                continue
            item = json.loads(line)
            key, value = item["key"], item["value"]
            if key == "header":
                summary = value.get("summary", "")
                parent = value.get("parentCommit")
                if parent is not None and parent != repo.state["branches"][rev]:
                    raise HubError(412, f"{rev} has moved on from parent commit {parent}")
            elif key == "file" and value.get("encoding") == "base64":
                added[value["path"]] = base64.b64decode(value["content"])
            elif key in ("deletedFile", "deletedFolder"):
                deleted.append(value["path"].rstrip("/") + ("/" if key == "deletedFolder" else ""))
            else:
                raise HubError(400, f"unsupported commit operation {key!r} (only regular files)")
        sha = repo.write_commit(rev, summary, added, deleted)
        self._send_json(
            {"success": True, "commitOid": sha, "commitUrl": f"{self._repo_url(repo)}/commit/{sha}"}
        )

    def create_tag(self, body: bytes, rtype: str, org: str, name: str, rev: str) -> None:
        self._require_token()
        repo = self._repo(rtype, org, name)
        tag = json.loads(body)["tag"]
        if tag in repo.state["tags"]:
            raise HubError(409, f"tag {tag} already exists")
        repo.set_tag(tag, repo.resolve(rev))
        self._send_json({})

    def delete_tag(self, body: bytes, rtype: str, org: str, name: str, tag: str) -> None:
        self._require_token()
        repo = self._repo(rtype, org, name)
        if tag not in repo.state["tags"]:
            raise HubError(404, f"tag {tag} not found", "RevisionNotFound")
        repo.set_tag(tag, None)
        self._send_json({})

    def resolve(
        self, body: bytes, org: str, name: str, rev: str, path: str, rtype: str | None = None
    ) -> None:
        repo = self._repo(rtype, org, name)
        sha = repo.resolve(rev)
        blob = repo.commit(sha)["files"].get(path)
        if blob is None:
            raise HubError(404, f"{path} not found at {rev}", "EntryNotFound")
        content = repo.blob(blob)
        headers = {
            "Content-Type": "application/octet-stream",
            "X-Repo-Commit": sha,
            "ETag": f'"{blob}"',
            "Accept-Ranges": "bytes",
        }
        span = re.fullmatch(r"bytes=(\d+)-(\d*)", self.headers.get("Range", ""))
        if span:  # huggingface_hub resumes interrupted downloads with a Range request
            start = int(span.group(1))
            end = min(int(span.group(2) or len(content) - 1), len(content) - 1)
            headers["Content-Range"] = f"bytes {start}-{end}/{len(content)}"
            self._send(HTTPStatus.PARTIAL_CONTENT, content[start : end + 1], headers)
            return
        self._send(200, content, headers)
