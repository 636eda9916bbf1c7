"""softraster.backends.numba_cache: a kernel's disk cache follows what it is compiled from."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from softraster.backends.numba_cache import dependency_digest  # noqa: E402

HELPERS = """
import numpy as np
from numba import njit
SCALE = {scale}
TABLE = np.array({table}, np.float32)

@njit(inline="{inline}")
def helper(x):
    return x * SCALE + TABLE[0]

@njit
def unrelated(x):
    return x - {unrelated}
"""

KERNEL = """
from numba import njit
from helpers import helper

@njit
def kernel(x):
    return helper(x) + 1
"""


KERNEL_THROUGH_MODULE = """
from numba import njit
import helpers as H

@njit
def kernel(x):
    return H.helper(x) + H.SCALE
"""


def _kernel(scale=2, table="[0.5]", inline="always", unrelated=1, blank_lines=0, source=KERNEL):
    """``kernel`` of a module that calls ``helper`` of another (both built from source, never compiled)."""
    helpers = types.ModuleType("helpers")
    exec(compile("\n" * blank_lines + HELPERS.format(scale=scale, table=table, inline=inline, unrelated=unrelated),
                 "helpers.py", "exec"), helpers.__dict__)
    sys.modules["helpers"] = helpers
    try:
        namespace = {"__name__": "kernels"}
        exec(compile(source, "kernels.py", "exec"), namespace)
    finally:
        del sys.modules["helpers"]
    return namespace["kernel"]


def test_the_digest_follows_a_callee_in_another_module_its_globals_and_options():
    base = dependency_digest(_kernel())
    assert dependency_digest(_kernel()) == base
    assert dependency_digest(_kernel(scale=3)) != base  # a constant the callee reads
    assert dependency_digest(_kernel(table="[0.25]")) != base  # an array it reads
    assert dependency_digest(_kernel(inline="never")) != base  # its compile options


def test_the_digest_follows_what_the_kernel_reads_through_a_module():
    base = dependency_digest(_kernel(source=KERNEL_THROUGH_MODULE))
    assert dependency_digest(_kernel(source=KERNEL_THROUGH_MODULE)) == base
    assert dependency_digest(_kernel(scale=3, source=KERNEL_THROUGH_MODULE)) != base  # H.SCALE, and helper's SCALE
    assert dependency_digest(_kernel(table="[0.25]", source=KERNEL_THROUGH_MODULE)) != base  # H.helper's array
    assert dependency_digest(_kernel(unrelated=5, source=KERNEL_THROUGH_MODULE)) == base  # H.unrelated: not read


def test_the_digest_ignores_what_the_kernel_does_not_reach():
    base = dependency_digest(_kernel())
    assert dependency_digest(_kernel(unrelated=5)) == base  # another function of the helpers' module
    assert dependency_digest(_kernel(blank_lines=3)) == base  # line numbers


def test_the_digest_follows_the_helpers_code():
    edited = _kernel()
    base = dependency_digest(edited)
    helper_src = HELPERS.format(scale=2, table="[0.5]", inline="always", unrelated=1).replace("x * SCALE", "x / SCALE")
    helpers = types.ModuleType("helpers")
    exec(compile(helper_src, "helpers.py", "exec"), helpers.__dict__)
    edited.py_func.__globals__["helper"] = helpers.helper
    assert dependency_digest(edited) != base


COMPILER = """
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_machinery import FunctionPass, register_pass
from numba.core.typed_passes import NopythonRewrites

@register_pass(mutates_CFG=False, analysis_only=True)
class Noted(FunctionPass):
    _name = "noted_{name}"
    def __init__(self):
        FunctionPass.__init__(self)
    def run_pass(self, state):
        return {result}

class Compiler(CompilerBase):
    def define_pipelines(self):
        pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pm.add_pass_after(Noted, NopythonRewrites)
        pm.finalize()
        return [pm]
"""


def _kernel_compiled_by(name="a", result=False, from_base=False):
    """A kernel with ``pipeline_class=Compiler``, ``Compiler`` built from source (never compiled);
    ``from_base``: ``Compiler`` only inherits the pipeline, from a class of the same module."""
    source = COMPILER.format(name=name, result=result)
    if from_base:
        source = source.replace("class Compiler(CompilerBase):", "class Base(CompilerBase):")
        source += "\nclass Compiler(Base):\n    pass\n"
    compiler = {"__name__": "compiler"}
    exec(compile(source, "compiler.py", "exec"), compiler)
    namespace = {"__name__": "kernels", "Compiler": compiler["Compiler"]}
    exec(compile("from numba import njit\n@njit(pipeline_class=Compiler)\ndef kernel(x):\n    return x + 1\n",
                 "kernels.py", "exec"), namespace)
    return namespace["kernel"]


def test_the_digest_follows_the_code_of_the_compiler_a_kernel_is_compiled_by():
    base = dependency_digest(_kernel_compiled_by())
    assert dependency_digest(_kernel_compiled_by(name="b")) == base  # (a pass's name is no code)
    assert dependency_digest(_kernel_compiled_by(result=True)) != base  # an edit of a pass it runs


def test_the_digest_follows_the_compilers_own_base_classes():
    base = dependency_digest(_kernel_compiled_by(from_base=True))
    assert dependency_digest(_kernel_compiled_by(result=True, from_base=True)) != base


INTRINSIC = """
from numba import njit, types
from numba.extending import intrinsic

@intrinsic
def hint(typingctx):
    def codegen(context, builder, signature, args):
        builder.function.attributes.add("{attribute}")
        return context.get_dummy_value()
    return types.none(), codegen

@njit
def kernel(x):
    hint()
    return x + 1
"""


def test_the_digest_follows_the_code_generator_of_an_intrinsic_the_kernel_calls():
    def kernel(attribute):
        namespace = {"__name__": "kernels"}
        exec(compile(INTRINSIC.format(attribute=attribute), "kernels.py", "exec"), namespace)
        return namespace["kernel"]

    assert dependency_digest(kernel("alwaysinline")) == dependency_digest(kernel("alwaysinline"))
    assert dependency_digest(kernel("noinline")) != dependency_digest(kernel("alwaysinline"))


CHILD = """
import json, sys
import numpy as np
from softraster.backends import numba_tolerance_kernels as K
assert K.__file__.startswith(sys.argv[1]), K.__file__
# one unsure fragment, key 0.5, over farthest_z = -inf: pass 1 keeps np_maximum(-inf, 0.5)
farthest = np.full(1, -np.inf)
i64, f64, b1 = np.zeros(1, np.int64), np.zeros(1, np.float64), np.zeros(1, np.bool_)
K.pass1_blockers(i64, i64, b1, b1, np.full(1, 0.5), f64, i64, True, np.zeros(1, np.bool_), np.full(1, np.inf),
                 farthest, i64, i64)
stats = K.pass1_blockers.stats
print(json.dumps({"farthest": float(farthest[0]), "hits": sum(stats.cache_hits.values())}))
"""


def test_an_edit_of_an_inlined_helper_module_recompiles_the_kernels_that_inline_it(tmp_path):
    """numba_tolerance_kernels.pass1_blockers inlines numba_kernels.np_maximum: after an edit
    of numba_kernels.py alone, a warm disk cache must not give the old helper's result."""
    import softraster

    copy = tmp_path / "src"
    shutil.copytree(Path(softraster.__file__).parent, copy / "softraster",
                    ignore=shutil.ignore_patterns("__pycache__", "assets"))
    env = dict(os.environ, PYTHONPATH=str(copy), NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def run():
        out = subprocess.run([sys.executable, "-c", CHILD, str(copy)], env=env, cwd=tmp_path, capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.strip().splitlines()[-1])

    assert run() == {"farthest": 0.5, "hits": 0}  # compiled
    assert run() == {"farthest": 0.5, "hits": 1}  # loaded from the cache
    helpers = copy / "softraster" / "backends" / "numba_kernels.py"
    source = helpers.read_text()
    old = "    if a > b or a != a:\n        return a\n    return b\n"
    assert source.count(old) == 1, "numba_kernels.np_maximum changed: update this test's edit"
    helpers.write_text(source.replace(old, textwrap.indent("return a\n", "    ")))  # np_maximum(a, b) = a
    assert run() == {"farthest": -np.inf, "hits": 0}  # compiled again, with the edited helper
