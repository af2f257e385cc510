"""The targets of issue 6, met or missed, from the named measurements of a run."""

from __future__ import annotations

from bench_harness import Bench


def targets(b: Bench) -> list[dict]:
    m = b.m
    out = []

    def t(name, value, ok, target, note=""):
        out.append(dict(target=name, value=value, target_value=target,
                        met=None if value is None else bool(ok), note=note))

    v = m.get("ivp_ratio_float64")
    t("one 30 s run vs solve_ivp RK45 (float64)", v, v is not None and v >= 15, ">= 15x")
    v = m.get("ivp_diff_float64")
    t("trajectories agree (max position difference)", v, v is not None and v <= 1e-4,
      "<= 1e-4 m")
    v = m.get("single_compile_float64")
    t("compile of one run (float64)", v, v is not None and v < 2.0, "< 2 s")
    v = m.get("sharded_ns_4096")
    t("4096 variants x 30 s, 2 devices: ns per variant-step", v, v is not None and v <= 100,
      "<= 100 ns (moonshot 60)")
    v = m.get("sharded_ns_4096_float32")
    t("  the same in float32", v, v is not None and v <= 100, "<= 100 ns (moonshot 60)",
      "the model in float32: drifts 2 mm from float64 over a 30 s surge (numpy section)")
    v = m.get("sharded_ratio_np_batch_ns")
    t("  vs numpy RK4 vectorised over the batch", v, v is not None and v >= 40, ">= 40x")
    v = m.get("sharded_ratio_ivp_seq_ns")
    t("  vs sequential solve_ivp", v, v is not None and v >= 500, ">= 500x")
    keys = ("grad_rev_ratio", "grad_rev_ckpt_ratio", "grad_rev_ckpt_out_ratio",
            "grad_rev_ckpt_unrolled_ratio", "grad_rev_ckpt_out_unrolled_ratio")
    v = min((m[k] for k in keys if k in m), default=None)
    t("reverse-mode gradient / forward (best of the variants)", v,
      v is not None and v <= 5, "<= 5x")
    # checkpoint='output' keeps, per RK4 step of log: the three per-step views of the input
    # voltages the reverse pass replays (3 x 3 thrusters x 8 B), the state at each output
    # (18 x 8 B / 10 steps) and the outputs themselves (9 channels x 8 B / 10 steps).
    g = m.get("grad_mem_growth_output")
    floor = 3 * 3 * 8 + 18 * 8 / 10 + 9 * 8 / 10
    t("gradient memory growth with log length (checkpoint='output')", g,
      g is not None and g <= 1.05 * floor, f"{floor:.1f} B/step (+5%)",
      "tape bytes per RK4 step of log: the replayed input voltages (72 B/step), the state "
      "at each output (14.4) and the outputs (7.2); nothing per step of the integration")
    v = m.get("fit_wall")
    row = next((r for r in b.rows if r.get("key") == "fit_wall"), {})
    conv = bool(row.get("converged"))
    t("standard fit converged, wall incl. compile", v, v is not None and conv and v < 30,
      "< 30 s", "" if conv else "the fit did not report convergence")
    v = m.get("fit_ratio")
    row = next((r for r in b.rows if r.get("key") == "fit_ratio"), {})
    lower = bool(row.get("lower_bound"))
    ok = v is not None and v >= 30
    t("  vs least_squares + finite differences over numpy", v, ok, ">= 30x",
      "lower bound: least_squares stopped before reaching the cost" if lower else "")
    if lower and not ok:
        out[-1]["met"] = None
    return out
