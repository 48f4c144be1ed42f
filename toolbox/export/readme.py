"""The README.md written into an export: API, build, cross-compiling, correspondence to the Python."""

from __future__ import annotations

from typing import Any

from toolbox.export import cabi


def _field_table(fields: tuple[cabi.Field, ...]) -> str:
    rows = ["| member | type | meaning (unit, frame) |", "| --- | --- | --- |"]
    for f in fields:
        dims = "".join(f"[{n}]" for n in f.shape)
        rows.append(f"| `{f.name}` | `{f.ctype}{dims}` | {f.doc} |")
    return "\n".join(rows)


def _table(head: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _files_rows(P: str, nonlinear: bool = False) -> list[tuple[str, ...]]:
    cg, tp = "`casadi.CodeGenerator`", "template"
    nl_rows = [
        (
            f"`gen/{P}_nl_tilt_<axis>_hard.c`, `_soft.c`",
            cg,
            "the nonlinear tilt MPC's SQP iteration `(x, λ_x, λ_g, p) → (x⁺, λ_x⁺, λ_g⁺, g, kkt)` (the QP of "
            "the NLP linearised at x solved by DAQP, the full step) and its KKT check `(x, λ_x, λ_g, p) → "
            "(g, kkt)`: the very Functions `toolbox.mpc.tilt_nonlinear.sqp_functions` gives Python",
        ),
        (
            f"`src/{P}_nonlinear.c`",
            tp,
            "`NonlinearTiltMpc.solve`: attempts hard warm → hard cold → soft warm → soft cold, the shifted "
            "warm start, the SQP loop of `_Sqp.solve` and its acceptance, previous plan, zero jerk",
        ),
    ]
    return (nl_rows if nonlinear else []) + [
        (
            f"`gen/{P}_qp_<mpc>_hard.c`, `_soft.c`",
            cg,
            "the two halves of the composed Function `p → (x, traj, violation)` the Python backend "
            "evaluates: its QP data Function `CondensedQp.qp_data` (`p → (g, A, bounds)`) and what it "
            "does after the DAQP call (`x = x_from_z z`, outputs, feasibility check)",
        ),
        (
            f"`src/{P}_daqp.c`, `src/{P}_daqp.h`",
            tp,
            "DAQP called directly on a static workspace per QP, as CasADi's DAQP interface calls it "
            "(same settings, data layout and set-up), without its per-call allocation",
        ),
        (
            f"`gen/{P}_out_<mpc>.c`",
            cg,
            "`(x, p) → traj` of each MPC (`CondensedQp.outputs`), for the previous-plan and zero-jerk "
            "fallbacks",
        ),
        (
            f"`gen/{P}_impact_gen.c`",
            cg,
            "V(ψ), V'(ψ) of `ExactRotationImpactEstimator` (from the exact rotation (3)) and (28) of "
            "`PaperImpactEstimator`, per axis",
        ),
        (f"`src/{P}_supervisor.c`", tp, "`Supervisor.update` (rules 1–6) with the config's thresholds"),
        (
            f"`src/{P}_impact.c`",
            tp,
            "the estimators' `predict()` case analysis, their constants printed exactly",
        ),
        (
            f"`src/{P}_mpc.c`",
            tp,
            "`Mpc.solve`: hard → soft → previous plan shifted → zero jerk; `checked()`; DAQP exit flags → "
            "status",
        ),
        (
            f"`src/{P}_step.c`",
            tp,
            "`Controller.step`: reference motion, jerk integration, hold along the axis, stop when fallen",
        ),
        (
            f"`src/{P}_tables.c`, `src/{P}_internal.h`, `include/{P}.h`",
            tp,
            "the MPC table (sizes, output offsets), config constants, the API",
        ),
        (
            "`src/casadi/*_wrap.c`",
            tp,
            "include one generated file each (its symbols stay local); a QP's wrapper holds its DAQP "
            "arrays and calls data → DAQP → post-solve",
        ),
        ("`example/`, `bench/`, `Makefile`, `CMakeLists.txt`", tp, "example, benchmark, build"),
    ]


def _python_rows(P: str, nonlinear: bool = False) -> list[tuple[str, ...]]:
    nl_rows = [
        (
            f"`{P}_nl_solve`, `attempt`, `shifted`, `sqp_solve`",
            "`NonlinearTiltMpc.solve`, `_attempt`, `_shifted`, `_Sqp.solve`",
        )
    ]
    return (nl_rows if nonlinear else []) + [
        (f"`{P}_init`, `{P}_reset`", "`Controller.__init__`, `Controller.reset`"),
        (f"`{P}_step`", "`Controller.step` (`_mpc_state`, `_apply_xy`, `_apply_tilt`, `_stop`, `_command`)"),
        (
            f"`{P}_supervisor_update` (static `from_no_tilt`, `from_tilt`, `from_landing`, `go`, `stay`)",
            "`Supervisor.update`, `_from_no_tilt`, `_from_tilt`, `_from_landing`, `_go`, `_stay`",
        ),
        (
            f"`exact_predict`, `paper_predict`, `{P}_impact_acceleration`",
            "`ExactRotationImpactEstimator.predict`, `PaperImpactEstimator.predict`, `tilt_acceleration`",
        ),
        (
            f"`{P}_mpc_solve`, `shift`, `backend_status`",
            "`Mpc.solve`, `Mpc._shift`, `CasadiConicBackend._status` + `checked`",
        ),
        ("`pack`", "`toolbox.mpc.state.pack_parameters`"),
    ]


def export_readme(prep, manifest: dict[str, Any]) -> str:
    """The README of the export described by ``prep`` (a PreparedExport) and its ``manifest``."""
    P, PU = prep.prefix, prep.prefix.upper()
    ctrl = prep.controller_config
    mpcs = "\n".join(
        f"| {m['slot']} | `{m['name']}` | `{m['hard_function']}`, `{m['soft_function']}`, "
        f"`{m['outputs_function']}` | {m['n_decision']} jerks, "
        + (
            f"soft QP {m['n_x_soft']} variables |"
            if m.get("model") != "nonlinear"
            else f"NLP {m['n_x_hard']} variables (soft {m['n_x_soft']}), {m['n_g_hard']} rows |"
        )
        for m in manifest["mpcs"]
    )
    nonlinear = ctrl.tilt.model == "nonlinear"
    daqp_headers = ", ".join(manifest["daqp"]["headers"])
    files_table = _table(("files", "made by", "content"), _files_rows(P, nonlinear))
    python_table = _table(("C", "Python"), _python_rows(P, nonlinear))
    nl = ctrl.tilt.nonlinear
    nonlinear_section = (
        f"""
## The nonlinear tilt MPC

The controller config has `tilt.model: nonlinear`: the tilt MPCs are
`toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc` (exact rotation (3), multiple shooting, SQP with DAQP;
`sqp_iterations: {nl.sqp_iterations}`, `cold_start_iterations: {nl.cold_start_iterations}`, Hessian
`{nl.hessian}`). CasADi 3.8 can generate C for its `nlpsol('sqpmethod')` with DAQP, but the generated
solver ignores the QP's return flag (it takes the step of a failed QP) and returns neither its status
nor its iteration count, so the MPC's acceptance rules could not be reproduced from it. Instead one
SQP iteration is a composed CasADi Function (the continuity constraints linearised at the iterate, the
constant Gauss–Newton Hessian, DAQP, the full step) and a second one gives the KKT quantities; Python
evaluates these very Functions inside `_Sqp.solve`, and `src/{P}_nonlinear.c` runs the same loop
around their generated code: the real-time iteration from the previous primal-dual solution shifted
by the control period, the cold start, the acceptance (every QP solved, finite, linear constraints to
`solver.feasibility_check`, continuity residual below `CONTINUITY_ACCEPTANCE`), then the soft NLP, the
previous plan and zero jerks, and the plan by forward simulation. The warm starts (primal and dual,
per axis, hard and soft) live in the workspace and are cleared by `{P}_reset()`. `toolbox export
--verify` replays the recorded states through both and counts the SQP attempts of the tilt steps in
`verify/report.json` (`nonlinear_attempts`); on the paper configuration (N = 16, 1000+ states) the
commands were measured bit-identical (max difference 0), against the tolerance 1e-8 of the linear
export.
"""
        if nonlinear
        else ""
    )
    ws_kib = (manifest["workspace_bytes_estimate"] + 1023) // 1024
    return f"""# `{P}`: the tilt-recovery controller as a C library

Generated by `toolbox export` (toolbox {manifest["toolbox_version"]}, CasADi {manifest["casadi_version"]})
for the robot config `{prep.robot_path.name}` (robot '{prep.robot_config.name}') and the controller config
`{prep.controller_path.name}`: horizon N = {ctrl.horizon}, T = {ctrl.sampling_period} s, control period
{ctrl.resolve_period} s, impact estimator `{ctrl.supervisor.impact_estimator}`, supervisor
{"enabled" if ctrl.supervisor.enabled else "disabled (baseline no-tilt controller only)"}.
`toolbox_export.json` records both configs (with their sha256) and what was generated.

One call of `{P}_step()` per control period does what `toolbox.control.controller.Controller.step` does in
Python: the supervisor of Fig. 4 with its impact estimator, the MPC of the supervisor state (DAQP; hard
QP, then soft QP, then the previous plan shifted by one sample, then zero jerks), and the commands.
{nonlinear_section}
## Build

```sh
make -j4              # build/lib{P}.a, build/lib{P}.so, build/example, build/bench
make check            # the example on example/states.csv against the Python controller's commands
cmake -S . -B build-cmake && cmake --build build-cmake -j4     # the same with CMake
```

The CasADi-generated files are large (the QP data of each MPC is straight-line code): a full `-O2`
build takes a few minutes on two cores; `make CASADI_OPT=-O0` builds much faster (same results, slower
step). Everything is compiled with `-Wall -Wextra -Werror`; the translation units holding
CasADi-generated code (`src/casadi/*.c`, `gen/{P}_impact_gen.c`) add `-Wno-unused-parameter
-Wno-unused-function` (the generated functions have unused arguments, and their API functions are made
`static` there). `-ffp-contract=off` keeps the arithmetic free of FMA contractions so that the results
match the Python ones on any target.

## API (`include/{P}.h`)

```c
#include "{P}.h"
static {P}_workspace ws;              /* ~{ws_kib} KiB: static or heap storage, not a small stack */

{P}_init(&ws);                        /* once (Controller.__init__) */
for (;;) {{                             /* every {ctrl.resolve_period} s */
    {P}_input in = {{0}};  {P}_output out;
    /* fill in: t, b, c, psi, psi_dot, psi_ddot, tilt_axis, yaw, yaw_rate, references */
    if ({P}_step(&in, &out, &ws) != {PU}_OK) {{ /* bad input: nothing changed */ }}
    /* send out.base_velocity, out.yaw_rate, out.upper_body_velocity */
}}
```

`{P}_reset()` forgets the supervisor history, the previous plans and the reference motion
(`Controller.reset`). `{P}_step()` returns `{PU}_ERR_INPUT` for a non-finite number or an unknown axis
and `{PU}_ERR_TIME` if `t` decreased, without changing anything (the Python raises `StateError`).
`{P}_impact_predict()` and `{P}_impact_tilt_acceleration()` expose the impact estimators alone;
`{P}_state_name()` etc. give the Python names of the codes.

Units: SI (m, s, rad, m/s, m/s², rad/s). World frame: x, y horizontal, z up; base frame: x forward,
y left, rotated by the yaw. `b`, `c` are "bar" positions (where the CoMs would be if the base had not
tilted); rows x, y; columns position, velocity, acceleration.

### `{P}_input`

{_field_table(cabi.INPUT_FIELDS)}

### `{P}_output`

{_field_table(cabi.OUTPUT_FIELDS)}

Codes: states `{PU}_NO_TILT`, `_TILT`, `_LANDING`, `_FALLEN`; axes `{PU}_AXIS_FRONT`, `_LEFT`,
`_RIGHT`, `_NONE` (-1); statuses `{PU}_STATUS_OPTIMAL`, `_INFEASIBLE`, `_MAX_ITERATIONS`,
`_NUMERICAL_ERROR`, `_CONSTRAINT_VIOLATION`, `_FAILED`, `_NONE` (-1, no QP when fallen); fallbacks
`{PU}_FALLBACK_NONE`, `_SOFT`, `_PREVIOUS_PLAN`, `_ZERO_JERK`, `_NO_PLAN` (-1). They are the indices
of the Python tuples `STATES`, `AXIS_NAMES`, `STATUSES`, `FALLBACKS`.

## What is generated by CasADi, what is templated

{files_table}

The MPCs (`toolbox.control.controller.build_mpcs`):

| slot | MPC | generated Functions | size |
| --- | --- | --- | --- |
{mpcs}

## Correspondence with the Python

{python_table}

The templates carry `py:` comments naming the Python they mirror, and write the arithmetic in the order
Python evaluates it: `dt**2` is the C library's `pow(dt, 2.0)` called through a volatile pointer (as
Python calls it; the compiler would otherwise fold it into `dt*dt`, one ulp away at times), `max(a, b)`
keeps `a` on ties as Python's does... Differences, by
design: the C checks every input up front (also the references and ψ̈) instead of raising half-way; it
does not keep the transition log and its reasons (only `changed` and a count); when DAQP fails, the
generated code does not return its iterate, so a failed solve whose iterate is not finite is reported
with DAQP's exit status where Python says `numerical_error` (the fallback taken is the same).

## DAQP, and cross-compiling

`src/{P}_daqp.c` calls DAQP (`#include <daqp/api.h>`, `<daqp/utils.h>`: `daqp_default_settings`,
`reset_daqp_workspace`, `update_ldp`, `activate_constraints`, `daqp_solve`) on workspaces it lays out
itself; the nonlinear tilt MPC's generated SQP code (if any) calls `setup_daqp`, `daqp_solve`,
`free_daqp_workspace`, `free_daqp_ldp` through CasADi's interface. For the host, `third_party/daqp/`
holds the headers and the static library `libdaqpstat.a` shipped in the casadi wheel (x86-64 Linux,
position-independent; MIT licence in `third_party/daqp/LICENSE`), and the build links it.

For another target compile DAQP from its sources (<https://github.com/darnstrom/daqp>, MIT): the
files `src/api.c src/auxiliary.c src/bnb.c src/daqp.c src/daqp_prox.c src/factorization.c src/utils.c`
and the headers of `include/` (the wheel's library holds exactly these objects, plus `codegen.c` which
is not needed). Use the DAQP release CasADi {manifest["casadi_version"]} was built with: its headers must
be identical to `third_party/daqp/include/daqp/` ({daqp_headers}) — check with
`diff -r <daqp>/include third_party/daqp/include/daqp`, because the code uses DAQP's structs
(`DAQPProblem`, `DAQPWorkspace`, `DAQPResult`, `DAQPSettings`) directly, and the static workspace
mirrors what that release's `setup_daqp` allocates (DAQP 0.5.1's headers are identical). Then

```sh
make CC=aarch64-linux-gnu-gcc AR=aarch64-linux-gnu-ar DAQP_SRC=/path/to/daqp      # or
cmake -S . -B build-arm -DCMAKE_TOOLCHAIN_FILE=<toolchain> -DDAQP_SOURCE_DIR=/path/to/daqp
```

(`DAQP_SRC` copies the headers to `build/daqp_include/daqp/` and compiles DAQP with `DAQP_CFLAGS`,
default `-DPROFILING` as DAQP's own CMake does; `-ffp-contract=off` is applied as everywhere.)

## Memory allocation

`{P}_step()` makes no heap call (malloc, calloc, realloc, free) for the linear MPCs: CasADi's generated
DAQP interface runs DAQP's `setup_daqp` at every QP solve (16 `malloc` and 16 `free`), so this export
does not use it. Each QP's wrapper (`src/casadi/{P}_qp_<mpc>_<kind>_wrap.c`) holds static arrays of
the sizes `setup_daqp` allocates, and `src/{P}_daqp.c` puts the workspace in the state a fresh
`setup_daqp` leaves it (Rinv, no RinvD, scaling 1 on the simple bounds, empty working set), forms the
LDP with `update_ldp` and `setup_daqp_ldp`'s mask, activates the equality constraints and calls
`daqp_solve`, with the settings CasADi's conic sets (`primal_tol`, `dual_tol`, `iter_limit`, the rest
DAQP's defaults) and its layout (sense 5 on equal bounds, A densified row-major, bounds [simple;
general]). These are DAQP's own floating-point operations in the same order: the numbers are
bit-identical to the Python backend's (`--verify`). The dense A is one array shared by all QPs
(`{P}_daqp_A`); the rest is per QP. A QP's data is generated as two Functions of the QP data's own
expressions: A (nonzeros kept in the QP's static array) and the rest (g and the bounds, every step). A
depends on few parameters (the yaw and the yaw rate of the no-tilt and landing QPs, none of the tilt
QPs'); it is evaluated again, and DAQP's LDP matrix (M, its row scaling, RinvD) formed again from it,
only when one of them changes bit for bit (`{P}_daqp_a_stale`), so a step at a constant yaw skips
about three quarters of the QP data's operations and DAQP's O(n·m) factorisation. While the LDP is
kept and the sense DAQP is given repeats, the state DAQP's activation of the equality constraints
leaves (an LDL' of their rows of M: 32 in a landing QP) is copied back from a snapshot instead of
computed again (`activate` in `src/{P}_daqp.c`). CasADi's `casadi_mtimes_dense` helper in `gen/` runs
its loops in another order that adds the products of each element in the same order (same numbers).
`make check-alloc [STATES=file.csv]` replays recorded states
(default `example/states.csv`) through `build/bench_alloc` (GNU ld `--wrap` of the four calls, counted
inside the step only) and fails unless there were none. A nonlinear tilt MPC's SQP Functions still call
DAQP through CasADi's interface, and allocate at each QP solve (`make check-alloc` fails for them).

## Worst case: iteration cap and warm starts

Every QP solve is capped at `{P.upper()}_DAQP_ITER_CAP` DAQP iterations (`src/{P}_daqp.h`; default the
controller's `solver.max_iterations`, as in Python; `make ITER_CAP=K` lowers it). A solve that reaches
the cap ends with DAQP's `EXIT_ITERLIMIT`: status `max_iterations`, then the fallback chain (soft QP,
previous plan shifted, zero jerk) as for any failed solve. `make WARM_START=1` seeds each QP with the
active set of its previous optimal solve (DAQP's sense bits; forgotten at `{P}_reset()` and after a
failed solve; a seed DAQP refuses falls back to a cold start). It changes DAQP's iterates, so the
numbers are no longer bit-identical to Python's. `{P}_qp_iterations_total()` counts DAQP iterations;
`build/bench` reports, per mode, the most iterations of a step and the worst state's time.

## Re-entrancy

The QPs' DAQP workspaces and their A are file-scope statics: run at most one `{P}_step()` at a time per
process; several workspaces stepped one after the other are fine (they share the kept A, a function of
the parameters only; with `WARM_START=1` they share the seeds).

## Verification

`toolbox export --verify` builds this folder, loads `build/lib{P}.so` with ctypes and compares its step
with the Python controller, step by step from the same initial state, on the measured states of the
shipped scenarios run in closed loop (and a copy with states that force every fallback); then runs
`build/example` on the same states (`verify/states.csv` against `verify/commands_python.csv`).
`--valgrind` repeats that under valgrind memcheck. The report is `verify/report.json`.
"""
