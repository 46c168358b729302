"""Nothing executes content from files: no pickle, marshal, shelve, eval/exec, yaml.load or
np.load(allow_pickle=True) in the sketchanim packages (checked on the syntax tree, so comments
and docstrings do not count), and database blobs are decoded with np.frombuffer only."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("core", "storage", "app", "sketchanim")

BANNED_MODULES = {"pickle", "cPickle", "_pickle", "marshal", "shelve", "dill", "cloudpickle", "joblib"}
BANNED_CALLS = {"eval", "exec", "compile", "__import__"}
# (file relative to the repo, what) -> why it is harmless. Empty: nothing needed so far.
ALLOWED: dict[tuple[str, str], str] = {}


def sources() -> list[Path]:
    out = [p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))]
    assert len(out) > 20, "package sources not found"
    return out


def findings(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, f"import {a.name}") for a in node.names if a.name.split(".")[0] in BANNED_MODULES]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in BANNED_MODULES:
            found.append((node.lineno, f"from {node.module} import"))
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else ""
            owner = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else ""
            if isinstance(f, ast.Name) and name in BANNED_CALLS:
                found.append((node.lineno, f"{name}()"))
            if owner == "yaml" and name in ("load", "unsafe_load", "load_all", "full_load"):
                found.append((node.lineno, f"yaml.{name}()"))
            if owner in ("np", "numpy", "torch") and name == "load":
                pickle_kw = [k for k in node.keywords if k.arg in ("allow_pickle", "weights_only")]
                if owner == "torch" or any(not (isinstance(k.value, ast.Constant) and k.value.value is False) for k in pickle_kw if k.arg == "allow_pickle"):
                    found.append((node.lineno, f"{owner}.load(allow_pickle)"))
            if name in ("loads", "load") and owner in BANNED_MODULES:
                found.append((node.lineno, f"{owner}.{name}()"))
    return found


def test_no_code_execution_from_content():
    bad = []
    for path in sources():
        rel = str(path.relative_to(REPO))
        for line, what in findings(path):
            if (rel, what) not in ALLOWED:
                bad.append(f"{rel}:{line}: {what}")
    assert not bad, "code that can execute file content:\n" + "\n".join(bad)


def test_the_checker_finds_what_it_looks_for(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text(
        "import pickle\nfrom marshal import loads\nimport numpy as np\nimport yaml\n"
        "eval('1')\nnp.load('x', allow_pickle=True)\nyaml.load(s)\npickle.loads(b'')\nnp.load('y')\n"
    )
    whats = [w for _, w in findings(sample)]
    assert whats == [
        "import pickle", "from marshal import", "eval()", "np.load(allow_pickle)", "yaml.load()", "pickle.loads()"
    ] or sorted(whats) == sorted(
        ["import pickle", "from marshal import", "eval()", "np.load(allow_pickle)", "yaml.load()", "pickle.loads()"]
    )


@pytest.mark.parametrize("module", ["storage/db_blobs.py", "storage/db_reads.py", "storage/db_schema.py"])
def test_database_blobs_are_decoded_with_frombuffer(module):
    tree = ast.parse((REPO / module).read_text(encoding="utf-8"))
    calls = {
        f"{n.func.value.id}.{n.func.attr}"
        for n in ast.walk(tree)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and isinstance(n.func.value, ast.Name)
    }
    assert "np.frombuffer" in calls
    assert not calls & {"np.load", "np.loads", "pickle.loads", "np.fromfile"}
