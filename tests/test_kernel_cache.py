"""numba's kernel cache is keyed on the sources that go into the kernels: an edit of any of them,
an inlined term included, compiles into a fresh folder (`sma_gym._kernel_cache`)."""

from __future__ import annotations

import ast
import importlib
import inspect
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from numba.core.dispatcher import Dispatcher

from sma_gym import _kernel_cache
from sma_gym._kernel_cache import KERNEL_SOURCES, cache_dir, source_hash

ROOT = Path(__file__).resolve().parents[1]


def copy_sources(root: Path) -> None:
    for name in KERNEL_SOURCES:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, root / name)


def test_an_edit_of_any_kernel_source_moves_the_cache(tmp_path):
    copy_sources(tmp_path)
    here = cache_dir()
    assert cache_dir(tmp_path).name == here.name  # the same sources, the same folder name
    assert cache_dir(tmp_path) == tmp_path / "sma_gym" / "__pycache__" / "numba" / here.name
    seen = {here.name}
    for name in KERNEL_SOURCES:
        original = (tmp_path / name).read_text()
        (tmp_path / name).write_text(original + "# an edit\n")
        seen.add(source_hash(tmp_path))
        (tmp_path / name).write_text(original)
    assert len(seen) == len(KERNEL_SOURCES) + 1
    assert source_hash(tmp_path) == here.name


def imports(path: Path) -> set[str]:
    """The modules that ``path`` imports (``from a.b import c``: ``a.b``)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
    return found


def test_the_sources_hold_every_module_that_numba_compiles_from():
    """Each module that imports numba is listed, and so is the module of each function that its
    compiled functions were made from (the terms of model_terms, the reward of rewards)."""
    compiling = {
        path.relative_to(ROOT).as_posix()
        for package in ("sma_gym", "observers", "controllers", "training")
        for path in (ROOT / package).glob("*.py")
        if "numba" in imports(path)
    }
    assert compiling <= set(KERNEL_SOURCES)
    origins = set()
    for name in sorted(compiling):
        module = importlib.import_module(name.removesuffix(".py").replace("/", "."))
        for value in vars(module).values():
            if isinstance(value, Dispatcher):
                origins.add(Path(inspect.getfile(value.py_func)).resolve().relative_to(ROOT).as_posix())
    assert {"sma_gym/model_terms.py", "sma_gym/rewards.py"} <= origins <= set(KERNEL_SOURCES)


def fresh_process(env: dict[str, str]) -> dict:
    """NUMBA_CACHE_DIR and a kernel's cache folder in a new process that imports sma_gym."""
    code = (
        "import json, os, sma_gym.model as m; "
        "print(json.dumps([os.environ.get('NUMBA_CACHE_DIR'), str(m.rates._cache._cache_path)]))"
    )
    return run_python(code, ROOT, env)


def run_python(code: str, root: Path, env: dict[str, str]):
    """The JSON that ``code`` prints last, run by a new Python on the sources under ``root``."""
    env = {**env, "PYTHONPATH": str(root)}
    command = [sys.executable, "-c", code]
    out = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=300, check=True)
    return json.loads(out.stdout.splitlines()[-1])


def own_environment() -> dict[str, str]:
    """This process's environment without a NUMBA_CACHE_DIR."""
    return {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", _kernel_cache.OURS)}


def test_import_points_numba_at_the_folder_of_the_sources(tmp_path):
    env = own_environment()
    folder, kernel_cache = fresh_process(env)
    assert folder == str(cache_dir()) and Path(kernel_cache).is_relative_to(cache_dir())
    # a folder set by the sma_gym of a parent process is recomputed, a user's is left alone
    stale = str(tmp_path / "stale")
    assert fresh_process({**env, "NUMBA_CACHE_DIR": stale, _kernel_cache.OURS: stale})[0] == folder
    mine = str(tmp_path / "mine")
    folder, kernel_cache = fresh_process({**env, "NUMBA_CACHE_DIR": mine})
    assert folder == mine and Path(kernel_cache).is_relative_to(mine)


def test_an_edit_of_an_inlined_term_reaches_the_cached_kernel(tmp_path):
    """A copy of the packages: model.rates, cached by a first process, inlines
    model_terms.joule_heating; after doubling that term a second process computes the new Ṫ, not
    the cached kernel's (with the cache keyed on model.py alone it did)."""
    for package in ("sma_gym", "observers"):
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    code = (
        "import json, sma_gym; from sma_gym import model; "
        "print(json.dumps(model.rates(-0.35, 0.0, 25.0, 1e8, 5.0, model.NO_BRANCH, 0.0, "
        "sma_gym.SMAArmParams().plant)[2]))"
    )
    before = run_python(code, tmp_path, own_environment())
    assert run_python(code, tmp_path, own_environment()) == before  # now from the cache
    terms = tmp_path / "sma_gym" / "model_terms.py"
    text = terms.read_text()
    assert text.count("return V * V * p[SLOT.INV_R]") == 1
    terms.write_text(text.replace("return V * V * p[SLOT.INV_R]", "return 2.0 * V * V * p[SLOT.INV_R]"))
    assert run_python(code, tmp_path, own_environment()) == 2.0 * before  # at 25 °C: no convection


def test_every_kernel_is_compiled_without_fastmath():
    """fastmath would let LLVM reorder and contract floating-point operations per CPU: every
    numba dispatcher of the kernel modules is compiled with fastmath off."""
    from numba.core.registry import CPUDispatcher

    seen = 0
    for name in KERNEL_SOURCES:
        module = importlib.import_module(name.removesuffix(".py").replace("/", "."))
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher):
                seen += 1
                assert not value.targetoptions.get("fastmath", False), f"{name}: {value.__name__}"
    assert seen > 20
