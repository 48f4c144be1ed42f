"""The CasADi-generated part of the export (``casadi.CodeGenerator`` into ``gen/``) and its C wrappers.

:func:`generate_mpcs` generates, for every MPC of the export, its composed QP Functions (or a nonlinear
tilt MPC's SQP iteration and check Functions) and output Function, each with a wrapper into the
library's workspace, and the rows of the MPC tables; :func:`generate_impact` the impact estimators'
formulas (see :mod:`toolbox.export.codegen`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from toolbox.control.impact import (
    ExactRotationImpactEstimator,
    PaperImpactEstimator,
)
from toolbox.export.daqp_split import split_qp
from toolbox.export.prepare import NL_KINDS as _NL_KINDS
from toolbox.export.prepare import MpcExport, PreparedExport
from toolbox.export.templating import c_double, render
from toolbox.model.config import AXIS_NAMES
from toolbox.mpc.solve_mpc import Mpc
from toolbox.mpc.state import PARAMETER_LAYOUT
from toolbox.qp import sqp

_SZ_RE = re.compile(r"#define (\w+)_SZ_(ARG|RES|IW|W) (\d+)")
_DAQP_MEM_RE = re.compile(r"static struct casadi_daqp_data (casadi_f\d+_mem)\[")


_MTIMES_DENSE_LOOP = """  } else {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<nrow_x; ++j) {
        for (k=0; k<ncol_x; ++k) {
          z[j + i*nrow_x] += x[j + k*nrow_x] * y[k + i*ncol_x];
        }
      }
    }
  }
}"""
"""CasADi's ``casadi_mtimes_dense`` (z += x y, all column-major), not transposed: each z[j] accumulated
over k in a chain through memory (one load, add and store per product)."""

_MTIMES_DENSE_FAST = """  } else {
    /* (toolbox export) the loops over j and k swapped: each z[j + i*nrow_x] still gets its products
     * added in the order k = 0, 1, ..., so the numbers are the same, but the inner loop runs down a
     * column of x (contiguous, independent rows) instead of one memory-carried chain per z[j]. */
    for (i=0; i<ncol_y; ++i) {
      for (k=0; k<ncol_x; ++k) {
        const casadi_real yk = y[k + i*ncol_x];
        const casadi_real* xk = x + k*nrow_x;
        casadi_real* zi = z + i*nrow_x;
        for (j=0; j<nrow_x; ++j) {
          zi[j] += xk[j] * yk;
        }
      }
    }
  }
}"""


def _speed_up_helpers(c_file: Path) -> None:
    """Replace the non-transposed loop of CasADi's ``casadi_mtimes_dense`` in a generated file by the
    same products and sums in a faster loop order (:data:`_MTIMES_DENSE_FAST`: the order of the terms of
    every output element is kept, so the results are bit for bit the same). The CasADi-generated QPs use
    it for x = x_from_z z (n_x² products: 20736 in a 144-variable soft QP) and for a dense A z.

    The loop order is only valid if z overlaps neither x nor y: CasADi's generated ``mac`` writes its
    own work vector, initialised from its third argument, never one of its factors.
    Raises RuntimeError if the file has the helper with a body other than the one replaced (another
    CasADi version: check the new body, then update the two texts)."""
    text = c_file.read_text()
    if "void casadi_mtimes_dense(" not in text:
        return
    if text.count(_MTIMES_DENSE_LOOP) != 1:
        raise RuntimeError(f"{c_file.name}: casadi_mtimes_dense is not the body this export replaces")
    c_file.write_text(text.replace(_MTIMES_DENSE_LOOP, _MTIMES_DENSE_FAST))


def _generate(functions: list[ca.Function], name: str, folder: Path) -> tuple[Path, Path]:
    """One CasADi CodeGenerator for ``functions`` into ``folder/name.c`` and ``name.h`` (with
    :func:`_speed_up_helpers`)."""
    cg = ca.CodeGenerator(name, {"with_header": True})
    for f in functions:
        cg.add(f)
    cg.generate(str(folder) + os.sep)
    _speed_up_helpers(folder / f"{name}.c")
    return folder / f"{name}.c", folder / f"{name}.h"


def _generate_wrapped(
    root: Path,
    gen: Path,
    name: str,
    functions: list[ca.Function],
    template: str,
    prototype: str,
    sizes: dict,
    wrappers: list,
    prototypes: list,
    daqp: bool,
    **values: Any,
) -> None:
    """Generate ``functions`` into ``gen/name.c`` and write their C wrapper ``src/casadi/name_wrap.c``
    from ``template`` (``gen=name`` and, with ``daqp``, ``daqp_mem``: the one DAQP memory of the
    generated file, are added to ``values``); the generated sizes, the wrapper file and ``prototype``
    are added to the lists."""
    c_file, h_file = _generate(functions, name, gen)
    sizes.update(_sizes(h_file))
    if daqp:
        mems = _DAQP_MEM_RE.findall(c_file.read_text())
        if len(mems) != 1:
            raise RuntimeError(f"{c_file.name}: expected one DAQP memory, found {mems}")
        values["daqp_mem"] = mems[0]
    wrappers.append({"file": f"src/casadi/{name}_wrap.c", "gen": name})
    (root / wrappers[-1]["file"]).write_text(render(template, gen=name, **values))
    prototypes.append(prototype)


def _outputs_wrapper(
    root: Path,
    gen: Path,
    P: str,
    tag: str,
    outputs: ca.Function,
    mpc_name: str,
    sizes: dict,
    wrappers: list,
    prototypes: list,
    what: str,
    used_for: str,
    extra_res: str,
) -> str:
    """Generate an MPC's outputs Function (x, p) → trajectories and its C wrapper; returns the entry
    point's name (its prototype, the wrapper file and the generated sizes are added to the lists)."""
    entry = f"{P}_casadi_{tag}_outputs"
    _generate_wrapped(
        root,
        gen,
        f"{P}_out_{tag}",
        [outputs],
        "out_wrap.c.in",
        f"int {entry}(const double* x, const double* p, double* traj, {P}_workspace* ws);",
        sizes,
        wrappers,
        prototypes,
        daqp=False,
        P=P,
        entry=entry,
        function_name=outputs.name(),
        mpc_name=mpc_name,
        what=what,
        used_for=used_for,
        extra_res=extra_res,
    )
    return entry


def _sizes(header: Path) -> dict[str, dict[str, int]]:
    """``{function: {ARG, RES, IW, W}}`` from a generated header's ``*_SZ_*`` macros."""
    out: dict[str, dict[str, int]] = {}
    for fn, kind, n in _SZ_RE.findall(header.read_text()):
        out.setdefault(fn, {})[kind] = int(n)
    return out


def _jerk_offsets(mpc: Mpc, name: str) -> tuple[int, int]:
    """Offsets in ``traj`` of ``trajectories[name][0]`` (x, y; y = -1 for a 1-D output)."""
    sl, shape = mpc.hard.output_slices[name]
    if len(shape) == 2:  # CasADi stacks column-major: [x column; y column]
        return sl.start, sl.start + shape[0]
    return sl.start, -1


SNAPSHOT_WARM_ROOM = 16
"""Constraints beyond a QP's equality rows that the snapshot of its activation can hold (the
inequalities a warm start activates with them); see ``activate`` in ``templates/daqp.c.in``."""


def _parameter_name(i: int) -> str:
    """The name of entry ``i`` of the MPC parameter vector (:data:`toolbox.mpc.state.PARAMETER_LAYOUT`),
    e.g. 'yaw' or 'c[3]'."""
    k = 0
    for name, n in PARAMETER_LAYOUT.items():
        if i < k + n:
            return name if n == 1 else f"{name}[{i - k}]"
        k += n
    raise IndexError(f"parameter index {i} beyond the layout's {k}")


def _generate_daqp_qp(
    prep: PreparedExport,
    e: MpcExport,
    kind: str,
    qp,
    composed: ca.Function,
    root: Path,
    gen: Path,
    sizes: dict,
    wrappers: list,
    prototypes: list,
    qp_entries: list,
) -> str:
    """One QP of a linear MPC: its data and post-solve Functions (:func:`split_qp`) into
    ``gen/<P>_qp_<tag>_<kind>.c`` and the wrapper that calls DAQP between them on the QP's static
    workspace (``templates/qp_daqp_wrap.c.in``); returns the wrapper's entry point."""
    P = prep.prefix
    entry = f"{P}_casadi_{e.tag}_{kind}"
    name = f"{P}_qp_{e.tag}_{kind}"
    split = split_qp(qp, prep.controller_config.solver)
    functions = (split.a_data, split.rest, split.post)
    _, h_file = _generate(list(functions), name, gen)
    generated = _sizes(h_file)
    sizes.update(generated)
    n, na = split.n_x, split.n_a
    sp = split.a_sparsity
    work = max(generated[f.name()]["W"] for f in functions)
    # the data outputs but A (kept in the QP's static array) and z live in ws->w after the Functions'
    # own work vector
    sizes[f"{entry}_buffers"] = {"W": work + 4 * n + 2 * na}
    key = split.a_params
    # the snapshot of the activation: the equality rows and room for a warm start's seeds (an activation
    # with more is not kept); at most n, as DAQP's WS, lam, L, D and zldl hold n + 1 at most
    n_eq = int(np.sum(qp.is_equality))
    snap_cap = min(n_eq + SNAPSHOT_WARM_ROOM, n) if n_eq > 0 else 0
    s = split.settings
    iter_limit = int(s["iter_limit"])
    h = split.H.ravel(order="F")
    wrappers.append({"file": f"src/casadi/{name}_wrap.c", "gen": name})
    (root / wrappers[-1]["file"]).write_text(
        render(
            "qp_daqp_wrap.c.in",
            P=P,
            entry=entry,
            kind=kind,
            mpc_name=e.mpc.hard.name,
            qp_name=qp.name,
            composed_name=composed.name(),
            data_name=split.data.name(),
            a_name=split.a_data.name(),
            rest_name=split.rest.name(),
            a_params_doc=(
                "A depends on "
                + ", ".join(f"p[{i}] ({_parameter_name(i)})" for i in key)
                + " only: it is evaluated again, and DAQP's LDP matrix formed again from it, only when"
                "\n *      they change (bit for bit)"
                if key
                else "A is a constant: it is evaluated, and DAQP's LDP matrix formed from it, at the first"
                "\n *      solve only"
            ),
            n_key=len(key),
            snap_cap=snap_cap,
            n_key_alloc=max(len(key), 1),
            a_key_index=", ".join(str(i) for i in key) or "0",
            post_name=split.post.name(),
            gen=name,
            n=n,
            na=na,
            work=work,
            primal_tol=c_double(s["primal_tol"]),
            dual_tol=c_double(s["dual_tol"]),
            iter_limit=iter_limit,
            hessian=",\n".join(
                "    " + ", ".join(c_double(x) for x in h[i : i + 8]) for i in range(0, h.size, 8)
            ),
            a_colind=", ".join(str(i) for i in sp.colind()),
            a_row=", ".join(str(i) for i in sp.row()) or "0",
            a_nnz=max(sp.nnz(), 1),
            a_nnz_true=sp.nnz(),
        )
    )
    prototypes.append(
        f"int {entry}(const double* p, double* x, double* traj, double* violation, "
        f"{P}_workspace* ws, int* exitflag);\nextern {P}_daqp_qp {entry}_qp;"
    )
    qp_entries.append({"entry": entry, "slot": e.slot, "kind": kind, "n": n, "na": na, "name": qp.name})
    return entry


def _generate_nonlinear(
    prep, e: MpcExport, index, gen, root, sizes, wrappers, table_rows, nl_rows, prototypes
):
    """Generate a nonlinear tilt MPC: per NLP its SQP iteration and check Functions (one file, one
    DAQP memory), its output Function; its rows of the MPC and NL tables."""
    P, m = prep.prefix, e.mpc
    nlps = []
    for kind in _NL_KINDS:
        iteration, check = e.sqp[kind]
        entry = f"{P}_casadi_{e.tag}_{kind}"
        _generate_wrapped(
            root,
            gen,
            f"{P}_nl_{e.tag}_{kind}",
            [iteration, check],
            "nl_wrap.c.in",
            f"int {entry}_iteration(const double* x, const double* lam_x, const double* lam_g, "
            f"const double* p, double* x_next, double* lam_x_next, double* lam_g_next, double* g, "
            f"double* kkt, {P}_workspace* ws, int* exitflag);",
            sizes,
            wrappers,
            prototypes,
            daqp=True,
            P=P,
            entry=entry,
            iteration_name=iteration.name(),
            check_name=check.name(),
            mpc_name=e.name,
            kind=kind,
        )
        prototypes.append(
            f"int {entry}_check(const double* x, const double* lam_x, const double* lam_g, const double* p, "
            f"double* g, double* kkt, {P}_workspace* ws);"
        )
        if iteration.nnz_out(4) != len(sqp.KKT_OUTPUTS):
            raise RuntimeError(f"{e.tag}: unexpected kkt size {iteration.nnz_out(4)}")
        nlps.append(f"{{{iteration.nnz_in(0)}, {iteration.nnz_in(2)}, {entry}_iteration, {entry}_check}}")
    out_entry = _outputs_wrapper(
        root,
        gen,
        P,
        e.tag,
        e.outputs,
        e.name,
        sizes,
        wrappers,
        prototypes,
        what="NonlinearTiltMpc._outputs, the plan by forward simulation",
        used_for="for every plan of the nonlinear tilt MPC",
        extra_res="    ws->res[1] = 0;   /* the violation: not needed */\n",
    )
    sl = m.output_slices
    jb, jc = sl["jerk_b"].start, sl["jerk_c"].start
    table_rows.append(
        f'    {{"{e.name}", {e.n_decision}, {e.n_decision}, {e.n_traj}, {{{jb}, -1}}, {{{jc}, -1}}, 1, '
        f"{c_double(m.frame_angle_offset)}, NULL, NULL, {out_entry}, {index}}},  /* slot {e.slot}: {e.tag} */"
    )
    nl_rows.append(f"    {{{e.slot}, {{{', '.join(nlps)}}}}},  /* {e.tag} */")
    if e.n_decision != 2 * m.N or e.outputs.nnz_in(0) != e.n_decision:
        raise RuntimeError(f"{e.tag}: unexpected decision vector size")


@dataclass
class GeneratedMpcs:
    """What :func:`generate_mpcs` produced: the sizes of each generated Function, the wrapper files,
    the rows of the C tables of MPCs and NLPs, the prototypes of the wrappers, and the QPs solved by
    DAQP directly (``entry``, ``slot``, ``kind``, ``n``, ``na``)."""

    sizes: dict[str, dict[str, int]]
    wrappers: list[dict[str, str]]
    table_rows: list[str]
    nl_rows: list[str]
    prototypes: list[str]
    qp_entries: list[dict[str, Any]] = field(default_factory=list)


def generate_mpcs(prep: PreparedExport, root: Path, gen: Path) -> GeneratedMpcs:
    """Generate every MPC's Functions into ``gen`` and their wrappers into ``root``."""
    P = prep.prefix
    sizes: dict[str, dict[str, int]] = {}
    wrappers: list[dict[str, str]] = []
    table_rows, prototypes = [], []
    nl_rows: list[str] = []
    qp_entries: list[dict[str, Any]] = []
    for e in prep.exports:
        if e.sqp is not None:
            _generate_nonlinear(
                prep, e, len(nl_rows), gen, root, sizes, wrappers, table_rows, nl_rows, prototypes
            )
            continue
        m = e.mpc
        entries = {}
        for kind, backend in zip(("hard", "soft"), m.backends, strict=True):
            entries[kind] = _generate_daqp_qp(
                prep,
                e,
                kind,
                backend.qp,
                backend.function,
                root,
                gen,
                sizes,
                wrappers,
                prototypes,
                qp_entries,
            )
        entries["outputs"] = _outputs_wrapper(
            root,
            gen,
            P,
            e.tag,
            e.outputs,
            m.hard.name,
            sizes,
            wrappers,
            prototypes,
            what="CondensedQp.outputs",
            used_for="used by the previous-plan and zero-jerk fallbacks",
            extra_res="",
        )
        soft_slices = m.soft_qp.output_slices  # the soft QP's outputs: the same named trajectories
        if e.soft.nnz_out(1) != e.hard.nnz_out(1) or soft_slices != m.hard.output_slices:
            raise RuntimeError(f"{e.tag}: hard and soft QPs have different output layouts")
        jb, jc = _jerk_offsets(m, "jerk_b"), _jerk_offsets(m, "jerk_c")
        has_frame = m.frame_angle_offset is not None
        table_rows.append(
            f'    {{"{m.hard.name}", {m.hard.n_decision}, {e.soft.nnz_out(0)}, {e.hard.nnz_out(1)}, '
            f"{{{jb[0]}, {jb[1]}}}, {{{jc[0]}, {jc[1]}}}, {int(has_frame)}, "
            f"{c_double(m.frame_angle_offset if has_frame else 0.0)}, {entries['hard']}, {entries['soft']}, "
            f"{entries['outputs']}, -1}},  /* slot {e.slot}: {e.tag} */"
        )
        if e.hard.nnz_out(0) != m.hard.n_decision or m.hard.n_decision % m.N:
            raise RuntimeError(f"{e.tag}: unexpected decision vector size {e.hard.nnz_out(0)}")

    return GeneratedMpcs(sizes, wrappers, table_rows, nl_rows, prototypes, qp_entries)


def generate_impact(
    prep: PreparedExport, gen: Path
) -> tuple[dict[str, list[str]], dict[str, dict[str, int]]]:
    """Generate the impact estimators' Functions (``V``, ``V'`` of each axis' exact estimator, (28) of
    each paper estimator) into ``gen``; their C names by kind, and their sizes."""
    P = prep.prefix
    psi = ca.SX.sym("psi")
    impact_functions, names = [], {"V": [], "dV": [], "acc28": []}
    for axis in AXIS_NAMES:
        ex: ExactRotationImpactEstimator = prep.estimators["exact_rotation"][axis]
        pa: PaperImpactEstimator = prep.estimators["paper"][axis]
        V, dV = ex.potential_functions
        for key, f in (("V", V), ("dV", dV), ("acc28", pa.acceleration_function)):
            fname = f"{P}_impact_{key}_{axis}"
            impact_functions.append(ca.Function(fname, [psi], [f(psi)], ["psi"], [key]))
            names[key].append(fname)
    _, impact_h = _generate(impact_functions, f"{P}_impact_gen", gen)
    return names, _sizes(impact_h)
