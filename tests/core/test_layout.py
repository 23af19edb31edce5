"""The layout's promises: light commands import no simulator or model, the dataset package has no
import cycle, and suite options are parsed by one typed parser with one kind of error."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from mmhub.cli import main
from mmhub.suite import OptionError, SuiteOptions, option

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("robosuite", "mujoco", "gymnasium", "cv2")


def imported_after(commands: list[list[str]]) -> set[str]:
    """Top-level packages (and mmhub modules) in sys.modules after running CLI commands in a fresh
    interpreter."""
    script = (
        "import json, sys\nfrom mmhub.cli import main\n"
        f"for argv in {commands!r}:\n    assert main(argv) == 0, argv\n"
        "print(json.dumps(sorted(sys.modules)))"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def test_listing_suites_and_families_imports_no_simulator_torch_or_model():
    modules = imported_after([["suites"], ["policies"], ["suites", "--options", "slip"]])
    top = {m.split(".")[0] for m in modules}
    assert not top & {*HEAVY, "torch", "lerobot"}, sorted(top & {*HEAVY, "torch", "lerobot"})
    assert not [m for m in modules if ".modeling_" in m or m.endswith(".env")]


def test_info_and_validate_import_no_simulator_or_model(mountaincar_dataset):
    modules = imported_after([["info", str(mountaincar_dataset)], ["validate", str(mountaincar_dataset)]])
    assert not {m.split(".")[0] for m in modules} & set(HEAVY)
    assert not [m for m in modules if m.startswith("mmhub.policies.") or m.endswith(".env")]


def module_imports(path: Path) -> set[str]:
    """mmhub modules a file imports at module level (imports inside functions are lazy on purpose)."""
    found = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mmhub"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("mmhub")}
    return found


def test_dataset_package_has_no_import_cycle():
    package = ROOT / "mmhub" / "datasets"
    graph = {
        f"mmhub.datasets.{p.stem}": {m for m in module_imports(p) if m.startswith("mmhub.datasets.")}
        for p in package.glob("*.py")
        if p.stem != "__init__"
    }
    done: set[str] = set()

    def visit(node: str, path: tuple[str, ...]) -> None:
        assert node not in path, f"import cycle: {' -> '.join((*path, node))}"
        if node not in done:
            for nxt in graph.get(node, ()):
                visit(nxt, (*path, node))
            done.add(node)

    for node in graph:
        visit(node, ())


def test_core_never_imports_suites_or_families_at_module_level():
    for path in (ROOT / "mmhub").rglob("*.py"):
        wrong = {m for m in module_imports(path) if m.startswith(("mmhub.envs", "mmhub.policies"))}
        assert not wrong, f"{path.relative_to(ROOT)} imports {wrong}"


@dataclass(frozen=True)
class ToyOptions(SuiteOptions):
    suite = "toy"
    speed: float = option(1.0, "how fast")
    count: int = option(3, "how many", scope="collect")
    colour: str = option("red", "which colour", ("red", "blue"), scope="env")
    loud: bool = option(False, "whether it is loud")
    limit: int | None = option(None, "an optional limit")


def test_options_are_typed_from_text_or_values():
    parsed = ToyOptions.parse(
        {"speed": "2.5", "count": "4", "colour": "blue", "loud": "yes", "limit": "none"}
    )
    assert parsed == ToyOptions(speed=2.5, count=4, colour="blue", loud=True, limit=None)
    assert ToyOptions.parse({"count": 5.0, "loud": True}).count == 5
    assert ToyOptions.parse({}).to_dict("collect") == {"speed": 1.0, "count": 3, "loud": False, "limit": None}


@pytest.mark.parametrize(
    "values, scope, message",
    [
        ({"speed": "fast"}, "both", "toy speed must be a number"),
        ({"count": "2.5"}, "both", "toy count must be a number"),
        ({"count": 2.5}, "both", "toy count must be a number"),
        ({"loud": "maybe"}, "both", "loud must be true or false"),
        ({"colour": "green"}, "env", r"unknown colour 'green' for toy; choose from \('red', 'blue'\)"),
        ({"count": "2"}, "env", r"toy environments take options \['colour', 'limit', 'loud', 'speed'\]"),
        ({"colour": "red"}, "collect", "toy demonstrations take options"),
    ],
)
def test_bad_options_name_the_option_and_the_cause(values, scope, message):
    with pytest.raises(OptionError, match=message):
        ToyOptions.parse(values, scope)


def test_suite_options_are_listed_and_checked_by_the_cli(tmp_path, capsys):
    assert main(["suites", "--options", "insertion"]) == 0
    listing = capsys.readouterr().out
    assert "modality (str, default 'teleop' one of ['teleop', 'kinesthetic']; collect)" in listing
    root = tmp_path / "ds"
    assert main(["collect", "mountaincar", "--episodes", "1", "--root", str(root), "--variation"]) == 2
    assert "mountaincar demonstrations take no options; got ['variation']" in capsys.readouterr().err
    assert not root.exists()  # refused before anything was written
    assert main(["collect", "insertion", "--episodes", "1", "--root", str(root), "--modality", "mouse"]) == 2
    assert "unknown teaching modality 'mouse' for insertion" in capsys.readouterr().err
