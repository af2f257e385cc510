"""What XLA and JAX make of the model: elementwise ops of a jaxpr, the optimised HLO loop body.

    count_jaxpr       elementwise arithmetic and transcendental ops as written (the jaxpr)
    loop_body_stats   fusions and instructions of the innermost while body of an optimised
                      HLO module (one RK4 step of a rollout)
"""

from __future__ import annotations

import math


def count_jaxpr(jaxpr, counts, mult=1):
    """Elementwise arithmetic and transcendental ops of a jaxpr, by output elements."""
    arith = {"add", "sub", "mul", "div", "neg", "max", "min", "abs", "sign", "square",
             "integer_pow", "pow", "rem", "add_any", "select_n", "gt", "lt", "ge", "le", "eq",
             "ne", "and", "or", "not"}
    transc = {"sin", "cos", "tan", "atan2", "sqrt", "rsqrt", "exp", "log", "tanh", "logistic",
              "log1p", "expm1", "asin", "acos", "atan", "cbrt"}
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        sub = []
        for key in ("jaxpr", "call_jaxpr", "fun_jaxpr"):
            if key in eqn.params:
                sub.append(eqn.params[key])
        if "branches" in eqn.params:
            sub.append(eqn.params["branches"][0])
        if sub:
            for s in sub:
                count_jaxpr(getattr(s, "jaxpr", s), counts, mult)
            continue
        size = max((math.prod(v.aval.shape) for v in eqn.outvars if hasattr(v.aval, "shape")),
                   default=1)
        if name in transc:
            counts["transcendentals"] += size * mult
            if name in ("sin", "cos"):
                counts["trig"] = counts.get("trig", 0) + size * mult
        elif name in arith:
            w = 1 if name not in ("integer_pow",) else max(1, abs(eqn.params.get("y", 2)) - 1)
            counts["flops"] += size * w * mult
        else:
            counts["other"][name] = counts["other"].get(name, 0) + 1


def loop_body_stats(text: str):
    """Fusion and instruction counts of the innermost while body of an optimised HLO module."""
    comps, cur, lines = {}, None, []
    for line in text.splitlines():
        s = line.strip()
        if (s.endswith("{") and ("(" in s) and not s.startswith("ROOT")
                and "=" not in s.split("(")[0]):
            cur = s.split()[0].lstrip("%")
            if cur == "ENTRY":
                cur = s.split()[1].lstrip("%")
            lines = []
            comps[cur] = lines
        elif s == "}":
            cur = None
        elif cur is not None:
            lines.append(s)
    bodies = []
    for _name, ls in comps.items():
        for s in ls:
            if " while(" in s and "body=" in s:
                bodies.append(s.split("body=")[1].split(",")[0].split()[0].lstrip("%"))
    inner = [bd for bd in bodies if bd in comps and not any(" while(" in s for s in comps[bd])]
    if not inner:
        return None
    body = comps[inner[0]]

    def called(ls, seen):
        out = list(ls)
        for s in ls:
            for key in ("branch_computations={", "true_computation=", "false_computation="):
                if key in s:
                    part = s.split(key)[1].split("}")[0]
                    for c in part.replace("%", "").split(","):
                        c = c.strip().split()[0] if c.strip() else ""
                        if c in comps and c not in seen:
                            seen.add(c)
                            out += called(comps[c], seen)
        return out

    allb = called(body, set())
    fusions = sum(1 for s in allb if " fusion(" in s)
    conds = sum(1 for s in body if " conditional(" in s)
    instr = sum(1 for s in allb if "=" in s and not s.startswith("ROOT tuple"))
    return dict(fusions=fusions, conditionals=conds, instructions=instr, n_bodies=len(bodies))
