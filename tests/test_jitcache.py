"""The numba kernels' user cache (frfid.jitcache): a second install of the same frfid
source (a new venv, a reinstall elsewhere) loads the kernels instead of compiling them."""

from __future__ import annotations

import ast
import contextlib
import importlib
import inspect
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import frfid
from frfid.jitcache import KERNEL_GROUPS, _digest, digest_sources, file_groups, source_digest

PROBE = (
    "from frfid.measure import welch\n"
    "import frfid, frfid.jitcache as j\n"
    "if not j.numba_enabled(): raise SystemExit(3)\n"
    "w = welch._kernels(True)[0]\n"
    "print(frfid.__file__, j.folder_name('measure/welch.py'), sum(w.stats.cache_hits.values()),"
    " sum(w.stats.cache_misses.values()), w.stats.cache_path)\n"
)


def _probe(pythonpath: Path, cache: Path, cwd: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(FRFID_CACHE_DIR=str(cache), PYTHONPATH=str(pythonpath))
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=cwd, capture_output=True,
                         text=True, timeout=600)
    if out.returncode == 3:
        pytest.skip("numba disabled (FRFID_NO_NUMBA)")
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_a_second_install_loads_the_kernels_from_the_user_cache(tmp_path):
    src = Path(frfid.__file__).resolve().parent
    cache = tmp_path / "cache"
    installs = []
    for name in ("venv1", "venv2"):  # two installs of the same source in different places
        dest = tmp_path / name / "frfid"
        shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__"))
        installs.append(dest.parent)
    first = _probe(installs[0], cache, tmp_path)
    second = _probe(installs[1], cache, tmp_path)
    assert first[0].startswith(str(installs[0])) and second[0].startswith(str(installs[1]))
    assert first[1] == second[1]  # same source, same digest
    assert (int(first[2]), int(first[3])) == (0, 1)  # compiled once
    assert (int(second[2]), int(second[3])) == (1, 0)  # loaded by the other install
    assert second[4].startswith(str(cache / "numba" / first[1]))
    # an edit of another group's source (the simulator's plant) keeps the Welch kernels
    plant = installs[1] / "frfid" / "simulate" / "plant.py"
    plant.write_text(plant.read_text() + "\n# edited\n")
    third = _probe(installs[1], cache, tmp_path)
    assert third[1] == first[1] and (int(third[2]), int(third[3])) == (1, 0)
    # an edit of the group's own source gives it a new folder (no stale kernel)
    welch = installs[1] / "frfid" / "measure" / "welch.py"
    welch.write_text(welch.read_text() + "\n# edited\n")
    fourth = _probe(installs[1], cache, tmp_path)
    assert fourth[1] != first[1] and (int(fourth[2]), int(fourth[3])) == (0, 1)


def test_prune_removes_only_long_unused_digest_folders(tmp_path):
    """Other checkouts' folders in use are kept; one unused for weeks goes."""
    import time

    from frfid.jitcache import STALE_S, _prune

    old, recent = tmp_path / "old", tmp_path / "recent"
    old.mkdir()
    recent.mkdir()
    past = time.time() - STALE_S - 3600
    os.utime(old, (past, past))
    _prune(tmp_path, "mine")
    assert not old.exists() and recent.is_dir() and (tmp_path / "mine").is_dir()


def _compiled_in(func, seen):  # noqa: ANN001, ANN202
    """Source files of ``func`` and of every function it calls through its globals,
    recursively (numba dispatchers by their ``py_func``): what numba compiles into it."""
    func = getattr(func, "py_func", func)
    if func in seen or not inspect.isfunction(func):
        return
    seen.add(func)
    codes = [func.__code__]
    while codes:  # nested code objects (closures, comprehensions)
        code = codes.pop()
        codes += [c for c in code.co_consts if inspect.iscode(c)]
        for name in code.co_names:
            target = func.__globals__.get(name)
            if target is not None and (inspect.isfunction(target) or hasattr(target, "py_func")):
                _compiled_in(target, seen)


def _constant_source(module_name: str, name: str) -> Path:
    """The file that assigns the module global ``name`` seen from ``module_name``,
    following ``from X import name`` chains (numba freezes such constants into a kernel)."""
    source = Path(inspect.getsourcefile(importlib.import_module(module_name))).resolve()
    for node in ast.parse(source.read_text()).body:
        if isinstance(node, ast.ImportFrom):
            for alias in node.names:
                if (alias.asname or alias.name) == name:
                    package = module_name if source.name == "__init__.py" else \
                        module_name.rsplit(".", 1)[0]
                    if node.level:
                        package = package.rsplit(".", node.level - 1)[0] if node.level > 1 \
                            else package
                        target = f"{package}.{node.module}" if node.module else package
                    else:
                        target = node.module
                    return _constant_source(target, alias.name)
    return source


def _constants_sources(functions) -> set[Path]:  # noqa: ANN001
    """Files defining the non-callable globals (numbers, tuples, arrays) the functions read."""
    files = set()
    for func in functions:
        codes = [func.__code__]
        while codes:
            code = codes.pop()
            codes += [c for c in code.co_consts if inspect.iscode(c)]
            for name in code.co_names:
                value = func.__globals__.get(name)
                if value is None or callable(value) or inspect.ismodule(value):
                    continue
                files.add(_constant_source(func.__globals__["__name__"], name))
    return files


def _group_kernels() -> dict[str, list]:
    """Each kernel group's entry kernels (what the stages call), by group."""
    from frfid.measure import local_kernel, lti, rig, welch
    from frfid.simulate import engine

    zwidth = importlib.import_module("frfid.analyze.zwidth")
    local = [getattr(local_kernel, name) for name in dir(local_kernel)
             if name.startswith(("_lpm_lines", "_lrm_lines", "_select_closed_loop"))]
    return {
        "simulate": [engine._kernel],
        "rig": [rig._closed_loop],
        "welch": [welch._window_segments, welch._add_products, welch._flush,
                  welch._line_estimates],
        "lti": [lti._sosfilt],
        "local": local,
        "zwidth": [zwidth._wall_kernel],
    }


def _sources(kernels) -> set[Path]:  # noqa: ANN001
    """Every file the kernels compile in (their call graphs) or freeze a constant from."""
    seen: set = set()
    for kernel in kernels:
        _compiled_in(kernel, seen)
    functions = {Path(inspect.getsourcefile(f)).resolve() for f in seen}
    return functions | _constants_sources(seen)


def _group_files(group: str) -> set[Path]:
    return {p.resolve() for p in digest_sources(group=group)}


@pytest.mark.parametrize("group", sorted(KERNEL_GROUPS))
def test_each_group_digest_covers_every_source_its_kernels_compile_in(group):
    """Walk each group's kernels' call graphs (numba compiles every function they call
    into them, and freezes the global constants they read): each of those files is in
    the group's digest, so an edit of it recompiles the group. A file missing from a
    group (say the inverse kinematics from the simulator's) fails here."""
    kernels = _group_kernels()[group]
    assert kernels, group
    sources = _sources(kernels)
    covered = _group_files(group)
    assert sources <= covered, (
        f"add to frfid.jitcache.KERNEL_GROUPS[{group!r}]: "
        f"{sorted(str(p) for p in sources - covered)}")


def test_the_simulator_group_holds_its_helpers_from_other_packages():
    """The walk finds the simulator's compiled-in files outside frfid/simulate (the
    kinematics' inverse and a constant of common.py, the friction of physics.py)."""
    package = Path(frfid.__file__).resolve().parent
    sources = _sources(_group_kernels()["simulate"])
    for name in ("kinematics/serial3r.py", "kinematics/parallel3.py", "kinematics/common.py",
                 "physics.py", "simulate/environment.py"):
        assert package / name in sources, name
    assert package / "physics.py" in _sources(_group_kernels()["rig"])


def test_every_dispatcher_is_keyed_by_the_groups_of_its_file():
    """Every numba dispatcher of the kernel modules (helpers compiled on their own, e.g.
    by a test or a standalone call) is cached under the groups of its file: its call
    graph must be inside those groups' files."""
    package = Path(frfid.__file__).resolve().parent
    names = {p.relative_to(package).with_suffix("").as_posix().replace("/", ".")
             for p in digest_sources()}
    checked = 0
    for name in sorted(names):
        module = importlib.import_module(f"frfid.{name}")
        for value in vars(module).values():
            func = getattr(value, "py_func", None)
            if func is None or not inspect.isfunction(func):
                continue
            home = Path(inspect.getsourcefile(func)).resolve().relative_to(package).as_posix()
            allowed = set().union(*(_group_files(g) for g in file_groups(home)))
            missing = _sources([value]) - allowed
            assert not missing, (func.__qualname__, home, sorted(map(str, missing)))
            checked += 1
    if os.environ.get("FRFID_NO_NUMBA", "") not in ("1", "true", "yes"):
        assert checked > 20


def test_every_module_that_makes_a_kernel_is_in_the_digest():
    """A new kernel module (one that uses maybe_jit or compiled) must be listed in a
    group too, and the groups name only files that exist; plots, stores and readers are
    not in them."""
    package = Path(frfid.__file__).resolve().parent
    makers = {path.resolve() for path in package.rglob("*.py")
              if path.name != "jitcache.py"
              and re.search(r"\bmaybe_jit\b|\bcompiled\(", path.read_text())}
    covered = {p.resolve() for p in digest_sources()}
    assert makers <= covered, (
        f"add to frfid.jitcache.KERNEL_SOURCES: {sorted(str(p) for p in makers - covered)}")
    assert all(p.is_file() for p in covered)
    assert package / "simulate" / "plots.py" not in covered


def test_an_edit_of_a_compiled_in_helper_changes_only_its_groups_digests(tmp_path):
    """Edit, in a copy of the package, the inverse kinematics the simulator kernel
    compiles in (a file other than the kernel's): the simulator group's digest, hence its
    cache folder, changes, the other groups' stay; the unedited copy has the installed
    package's digests."""
    from frfid.jitcache import group_digest

    src = Path(frfid.__file__).resolve().parent
    copy = tmp_path / "frfid"
    shutil.copytree(src, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert _digest(copy) == source_digest()
    assert all(_digest(copy, g) == group_digest(g) for g in KERNEL_GROUPS)
    ik = copy / "kinematics" / "serial3r.py"
    text = ik.read_text()
    assert "def inverse_scalar" in text
    ik.write_text(text.replace("def inverse_scalar", "def inverse_scalar  ", 1))
    assert _digest(copy) != source_digest()
    assert _digest(copy, "simulate") != group_digest("simulate")
    for group in ("rig", "welch", "lti", "local", "zwidth"):
        assert _digest(copy, group) == group_digest(group), group
    # physics.py is compiled into the rig and the simulator: an edit changes both
    phys = copy / "physics.py"
    phys.write_text(phys.read_text() + "\n# edited\n")
    assert _digest(copy, "rig") != group_digest("rig")
    assert file_groups("physics.py") == ("simulate", "rig")


LOAD_PROBE = (
    "import sys, numpy as np\n"
    "import frfid.jitcache as j\n"
    "from frfid.measure import lti\n"
    "if not j.numba_enabled(): raise SystemExit(3)\n"
    "if sys.argv[1] == 'refresh':  # numba's own path: every registry installed first\n"
    "    from numba.core.registry import cpu_target\n"
    "    cpu_target.target_context.refresh()\n"
    "k = j.compiled(lti._sosfilt, _nrt=False)  # as lti.sosfiltfilt compiles it\n"
    "sos = np.array([[0.2, 0.4, 0.2, 1.0, -0.5, 0.25], [1.0, -1.0, 0.0, 1.0, -0.9, 0.0]])\n"
    "x = np.sin(np.arange(2000) * 0.37) + np.cos(np.arange(2000) * 1.3)\n"
    "zi = np.array([[0.1, -0.2], [0.3, 0.0]])\n"
    "y, zk = x.copy(), zi.copy()\n"
    "k(sos, y, zk)\n"
    "yp, zp = x.copy(), zi.copy()\n"
    "lti._sosfilt(sos, yp, zp)  # the interpreted function\n"
    "print(y.tobytes().hex() == yp.tobytes().hex() and zk.tobytes() == zp.tobytes(),"
    " y.tobytes().hex()[:64], sum(k.stats.cache_hits.values()),"
    " 'numba.typed.typeddict' in sys.modules,"
    " __import__('numba.core.runtime', fromlist=['rtsys']).rtsys._init,"
    " 'numba.np.arrayobj' in sys.modules)\n"
)


def _load_probe(cache: Path, cwd: Path, mode: str) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(FRFID_CACHE_DIR=str(cache))
    out = subprocess.run([sys.executable, "-c", LOAD_PROBE, mode], env=env, cwd=cwd,
                         capture_output=True, text=True, timeout=600)
    if out.returncode == 3:
        pytest.skip("numba disabled (FRFID_NO_NUMBA)")
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_a_cached_kernel_loads_without_the_registry_refresh_and_gives_the_same_bits(tmp_path):
    """frfid's cache loads skip numba's refresh of every typing/lowering registry
    (jitcache._load_without_refresh): the loaded kernel is bit-identical to the
    interpreted function and to a load after the full refresh, and the process never
    imported the registries (numba's typed dict stands for them)."""
    cache = tmp_path / "cache"
    compiled_first = _load_probe(cache, tmp_path, "light")  # a miss: numba compiles
    light = _load_probe(cache, tmp_path, "light")
    full = _load_probe(cache, tmp_path, "refresh")
    assert compiled_first[0] == light[0] == full[0] == "True"
    assert compiled_first[1] == light[1] == full[1]
    assert (compiled_first[2], light[2], full[2]) == ("0", "1", "1")
    assert compiled_first[3] == "True"  # the compiler refreshes the registries itself
    assert light[3] == "False" and full[3] == "True"
    # an allocation-free kernel compiled without the runtime (_nrt=False) loads without
    # starting numba's runtime or importing its array-allocation module
    assert light[4:] == ["False", "False"]


def test_the_runtime_check_reads_the_machine_code() -> None:
    """jitcache._calls_runtime, on real numba libraries: a function that allocates refers
    to the NRT, one compiled _nrt=False that only indexes does not; an entry of another
    shape counts as needing it."""
    import numba
    import numpy as np

    from frfid.jitcache import _calls_runtime

    @numba.njit
    def allocates(n):
        return np.zeros(n).sum()

    @numba.njit(_nrt=False)
    def indexes(x):
        return x[0] * 2.0

    allocates(3)
    indexes(np.ones(2))
    for dispatcher, expected in ((allocates, True), (indexes, False)):
        (cres,) = dispatcher.overloads.values()
        assert _calls_runtime((cres.library.serialize_using_object_code(),)) is expected
    assert _calls_runtime(()) and _calls_runtime((("name", "bitcode", b"x"),))


def test_the_cached_load_patch_is_left_out_on_a_numba_without_its_private_members():
    # the patch calls numba's private Cache._index_key and its IO guard: on a numba
    # without them it must keep numba's own load (an AttributeError would be taken for
    # an unreadable entry and every run would compile again)
    from frfid import jitcache

    def own_load(self, sig, target_context):
        return "numba's own"

    class OtherNumbaCache:
        load_overload = own_load

    class Locator:
        pass

    class ThisNumbaCache(OtherNumbaCache):
        def _index_key(self, sig, codegen):
            return "key"

        def _guard_against_spurious_io_errors(self):
            return contextlib.nullcontext()

    jitcache._load_without_refresh(OtherNumbaCache, Locator)
    assert OtherNumbaCache.load_overload is own_load
    jitcache._load_without_refresh(ThisNumbaCache, Locator)
    assert ThisNumbaCache.load_overload is not own_load
    assert ThisNumbaCache().load_overload(None, None) == "numba's own"  # not frfid's locator
