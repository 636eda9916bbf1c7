"""How the Numba kernels are compiled: a Numba compiler for the kernels that inline helpers
taking arrays (no reference counting of copies that can only ever hold one array), and
:func:`inline_into_callers` for a helper that is better compiled once and inlined by LLVM,
and :func:`prefer_512_bit_vectors` for loops that run faster 16 lanes wide.

Why. Numba inlines a helper marked ``inline="always"`` by binding each of its parameters to
the caller's argument, ``param = arg``, in Numba's IR. Lowered, the copy of an array costs an
``NRT_incref`` of its memory (an atomic add, in a function LLVM cannot see into) and an
``NRT_decref`` where the copy dies. Numba's reference-count pruning (an LLVM pass) removes
such a pair only within one block, or one diamond of blocks; a helper with branches that
return (``_varyings``, ``_record_of_draw``, ``window_depth``, ...) keeps its pairs, so
``shade_pixels`` paid about 30 atomic operations and opaque calls per run of pixels of one
triangle, and figure 3's small triangles ran at half speed (the lit loop of 64 pixels was
vectorised all the same); ``numba_bounds_shade.colour_range_kernel`` ran 2.4 times slower.

The kernels used to get rid of them with ``parallel=True`` on serial loops: nothing was
parallelised, but Numba's parfor passes run ``ir_utils.simplify`` (copy propagation, dead
code removal), which removed the copies, at a compile cost of about 2 s per kernel (array
analysis, three rounds of copy propagation, parfor lowering). Every parallel sub-option
turned off (``parallel={'prange': False, ...}``) was about as fast and as slow to compile:
the passes themselves, not any sub-option, did it. Measured on this project's machine under
load (each kernel compiled alone in a fresh process, CPU seconds; its time on the recorded
calls of a figure 2 and a figure 3 frame, against ``parallel=True``'s):

===================  ================  ==============  ======================
kernel               plain njit        parallel=True   :class:`NoArrayCopies`
===================  ================  ==============  ======================
shade_pixels         4.4-5.4 s, 2.1x   6.0-6.8 s, 1    4.7-4.9 s, 1.0
colour_range_kernel  3.9 s, 2.4x       6.1 s, 1        4.1 s, 1.0
rasterize            2.5-3.5 s, 0.95x  4.4-5.4 s, 1    3.0-3.1 s, 0.95x
===================  ================  ==============  ======================

(``rasterize`` as rewritten since, a chunk of triangles at a time: 0.88x on figure 3.)

What. :class:`ShareInvariantArrays` removes only those copies, and only where that is exact:
a variable of a reference-counted type (an array) whose one definition is ``a = b``, where
``b`` is itself such a copy or is defined once outside every loop (a kernel's argument, an
array made before the loops), holds ``b``'s one value whenever it holds one; its uses are
given ``b`` and the copy is deleted. The machine code computes the same values: only the
reference counting of arrays that stay alive anyway goes. The pass costs some 0.03 s a
kernel where the parfor passes cost seconds, and the lowering it leaves is smaller.
"""

from __future__ import annotations

from numba import types
from numba.core import ir
from numba.core.analysis import compute_cfg_from_blocks
from numba.core.compiler import CompilerBase, DefaultPassBuilder
from numba.core.compiler_machinery import FunctionPass, register_pass
from numba.core.ir_utils import build_definitions, replace_vars_stmt
from numba.core.typed_passes import NopythonRewrites
from numba.extending import intrinsic


@register_pass(mutates_CFG=False, analysis_only=False)
class ShareInvariantArrays(FunctionPass):
    """Replace each copy of a reference-counted value that can only hold one value by that
    value's variable (see the module docstring); runs on typed IR, before lowering."""

    _name = "softraster_share_invariant_arrays"

    def __init__(self):
        FunctionPass.__init__(self)

    def run_pass(self, state):
        blocks, typemap = state.func_ir.blocks, state.typemap
        models = state.targetctx.data_model_manager
        definitions = build_definitions(blocks)
        cfg = compute_cfg_from_blocks(blocks)
        in_loops = set().union(*(loop.body for loop in cfg.loops().values()))
        once, copies = set(), {}  # variables assigned once outside loops; once-assigned copies
        for label, block in blocks.items():
            for stmt in block.body:
                if isinstance(stmt, ir.Assign) and len(definitions[stmt.target.name]) == 1:
                    name = stmt.target.name
                    if label not in in_loops:
                        once.add(name)
                    if (isinstance(stmt.value, ir.Var) and typemap[name] == typemap[stmt.value.name]
                            and models[typemap[name]].contains_nrt_meminfo()):
                        copies[name] = stmt.value
        shared = {}
        for name, source in copies.items():
            while source.name in copies:
                source = copies[source.name]
            if source.name in once:
                shared[name] = source
        if not shared:
            return False
        for block in blocks.values():
            body = [stmt for stmt in block.body if not (isinstance(stmt, ir.Assign) and stmt.target.name in shared)]
            for stmt in body:
                replace_vars_stmt(stmt, shared)
            block.body = body
        state.func_ir._definitions = build_definitions(blocks)
        return True


class NoArrayCopies(CompilerBase):
    """Numba's nopython pipeline with :class:`ShareInvariantArrays` after its typed rewrites:
    ``@njit(..., pipeline_class=NoArrayCopies)``."""

    def define_pipelines(self):
        pipeline = DefaultPassBuilder.define_nopython_pipeline(self.state)
        pipeline.add_pass_after(ShareInvariantArrays, NopythonRewrites)
        pipeline.finalize()
        return [pipeline]


@intrinsic
def inline_into_callers(typingctx):
    """Called first in a jitted function (not ``inline="always"``): gives the function LLVM's
    ``alwaysinline`` attribute, so that LLVM inlines it wherever it is called, before its
    loop passes (a call left in a loop keeps the loop from being vectorised).

    Why: Numba inlines a helper marked ``inline="always"`` into each call site in its own IR,
    running the helper's front end and copying its IR once per site (and so for the
    helpers it inlines in turn): ``shade_pixels``' fragment (``_run_fragment``, with
    ``fragment_colour`` and its clamps), inlined into the lit and the normals loop, cost
    about 1.4 s of its 5.2 s compile. Compiled as a function (once for each literal ``lit``,
    each with its own shader) and inlined by LLVM, the loops are the same machine code (the
    same instructions, as many of each) and as fast. A function's array arguments are
    reference-counted at its entry and exit: check in the caller's LLVM IR that Numba's
    pruning removed the pair (``_run_fragment``'s: the same ``NRT_incref`` / ``NRT_decref``
    calls as when Numba inlined it). (Its light as tuples instead, loaded once a run, made
    the shading 2-3 % slower on figure 3.)"""

    def codegen(context, builder, signature, args):
        builder.function.attributes.add("alwaysinline")
        return context.get_dummy_value()

    return types.none(), codegen


@intrinsic
def prefer_512_bit_vectors(typingctx):
    """Asks LLVM to vectorise the calling function's loops with 512-bit registers where the CPU
    has them (the function attribute ``"prefer-vector-width"="512"``): for AVX-512 CPUs LLVM
    prefers 256-bit ones, and the vertex loop runs some 1.4 times faster with 16 lanes than
    with 8 on this project's machine. The same operations lane by lane: the same bits. A hint
    only: on other CPUs, or if llvmlite's attribute set changes (it takes LLVM's keyword
    attributes only; this string attribute is added past that check), nothing changes."""

    def codegen(context, builder, signature, args):
        try:
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        except Exception:  # (a hint: never worth failing for)
            pass
        return context.get_dummy_value()

    return types.none(), codegen
