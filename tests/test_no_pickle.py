"""Nothing in the project loads pickle or another code-executing format: grammar files,
models, recordings and messages are parsed as data.

Every Python file of the project (outside hidden and build directories) is parsed with
`ast` and searched for: imports of pickle-like modules (pickle, marshal, shelve, dill,
cloudpickle, joblib), ``eval``/``exec``/``compile`` calls, ``yaml.load`` without a safe
loader (and ``yaml.unsafe_load``/``full_load``), ``np.load`` without
``allow_pickle=False``, ``torch.load`` without ``weights_only=True`` and
``pandas.read_pickle``. `ALLOWED` lists the only exception, with its reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BANNED_MODULES = {"pickle", "cPickle", "_pickle", "marshal", "shelve", "dill", "cloudpickle",
                  "joblib"}
CODE_CALLS = {"eval", "exec", "compile"}
SAFE_LOADERS = {"SafeLoader", "CSafeLoader", "BaseLoader", "CBaseLoader"}
UNSAFE_YAML = {"unsafe_load", "unsafe_load_all", "full_load", "full_load_all"}
SKIP_DIRS = {"build", "dist", "node_modules", "__pycache__"}
#: (file, problem) -> why it is safe.
ALLOWED = {
    ("tests/test_schemas.py", "imports pickle"):
        "checks that codec.DecodeError survives pickle.loads(pickle.dumps(e)) of an object "
        "the test made itself (exceptions crossing process pools); nothing is read from a "
        "file or the network",
}


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return ""


def _keyword(call: ast.Call, name: str) -> ast.AST | None:
    for kw in call.keywords:
        if kw.arg == name:
            return kw.value
    return None


def _is_constant(node: ast.AST | None, value: object) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def problems(source: str, where: str = "<source>") -> list[str]:
    """Each unsafe load in ``source`` as ``where:line: what``."""
    out = []
    for node in ast.walk(ast.parse(source, where)):
        line = getattr(node, "lineno", 0)
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in BANNED_MODULES:
                    out.append(f"{where}:{line}: imports {alias.name}")
        elif isinstance(node, ast.ImportFrom):
            if (node.module or "").split(".")[0] in BANNED_MODULES:
                out.append(f"{where}:{line}: imports from {node.module}")
            for alias in node.names:
                if alias.name in UNSAFE_YAML | {"read_pickle"}:
                    out.append(f"{where}:{line}: imports {alias.name}")
        elif isinstance(node, ast.Call):
            name = _dotted(node.func)
            last = name.rsplit(".", 1)[-1]
            if name in CODE_CALLS or name in {f"builtins.{c}" for c in CODE_CALLS}:
                out.append(f"{where}:{line}: calls {name}()")
            elif last in UNSAFE_YAML or last == "read_pickle":
                out.append(f"{where}:{line}: calls {name}()")
            elif name in ("yaml.load", "yaml.load_all"):
                loader = _keyword(node, "Loader")
                if loader is None and len(node.args) > 1:
                    loader = node.args[1]
                if loader is None or _dotted(loader).rsplit(".", 1)[-1] not in SAFE_LOADERS:
                    out.append(f"{where}:{line}: {name}() without a safe Loader")
            elif name in ("np.load", "numpy.load"):
                if not _is_constant(_keyword(node, "allow_pickle"), False):
                    out.append(f"{where}:{line}: {name}() without allow_pickle=False")
            elif name == "torch.load":
                if not _is_constant(_keyword(node, "weights_only"), True):
                    out.append(f"{where}:{line}: torch.load() without weights_only=True")
    return out


def project_files() -> list[Path]:
    files = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if any(part.startswith(".") or part in SKIP_DIRS for part in rel.parts[:-1]):
            continue
        files.append(path)
    return sorted(files)


def test_no_source_loads_code_executing_formats():
    files = project_files()
    assert len(files) > 20 and ROOT / "services" / "runtime" / "security.py" in files
    found = []
    for path in files:
        rel = str(path.relative_to(ROOT))
        found += [p for p in problems(path.read_text(encoding="utf-8"), rel)
                  if (rel, p.split(": ", 1)[1]) not in ALLOWED]
    assert not found, "unsafe loads:\n" + "\n".join(found)


@pytest.mark.parametrize("bad", [
    "import pickle",
    "import pickle as p",
    "from pickle import loads",
    "import marshal",
    "import shelve",
    "from joblib import load",
    "import dill.settings",
    "eval(text)",
    "exec(code)",
    "compile(src, 'f', 'exec')",
    "yaml.load(text)",
    "yaml.load(text, Loader=yaml.Loader)",
    "yaml.load(text, yaml.FullLoader)",
    "yaml.load_all(text)",
    "yaml.unsafe_load(text)",
    "yaml.full_load(text)",
    "from yaml import unsafe_load",
    "np.load('x.npy')",
    "np.load('x.npz', allow_pickle=True)",
    "numpy.load(f, allow_pickle=flag)",
    "torch.load('m.pt')",
    "pd.read_pickle('x')",
])
def test_the_checker_catches(bad):
    assert problems(bad), bad


@pytest.mark.parametrize("good", [
    "yaml.safe_load(text)",
    "yaml.load(text, Loader=yaml.SafeLoader)",
    "yaml.load(text, yaml.CSafeLoader)",
    "np.load('x.npz', allow_pickle=False)",
    "torch.load('m.pt', weights_only=True)",
    "ast.literal_eval(text)",
    "json.loads(text)",
    "model.eval()",  # a method of that name, not the builtin
    "re.compile(pattern)",
])
def test_the_checker_passes(good):
    assert not problems(good), good
