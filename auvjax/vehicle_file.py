"""The vehicle TOML file (``formats.md``): reader, writer, builtin vehicles and the file's rules.

The rules (each key's shape and sign) are the coefficient fields' metadata in
:mod:`auvjax.vehicle`; this module applies them to a parsed document (:func:`parse_vehicle`,
:func:`parse_thrusters`) and to a vehicle made in code (:func:`check_vehicle`), and writes a
vehicle back in the same layout (:func:`dump_vehicle`), so that what is written loads again.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from auvjax.fields import leaf_value, leaves
from auvjax.io import one_line, read_input, toml_string
from auvjax.vehicle import (
    ANY,
    ATTITUDES,
    DIRECTION,
    FRACTION,
    INERTIA,
    NON_NEGATIVE,
    POSITIVE,
    Body,
    Drag,
    Instruments,
    Thruster,
    Vehicle,
    VehicleError,
    coefficient_fields,
    spec,
)

__all__ = [
    "load_vehicle",
    "parse_vehicle",
    "parse_thrusters",
    "load_thrusters",
    "dump_vehicle",
    "dump_thrusters",
    "save_vehicle",
    "builtin_vehicles",
    "check_vehicle",
    "table_schema",
    "THRUSTER_NAME",
]

# Optional top-level keys (documented in README): a free-text description, the attitude
# chart, the supply voltage of ESC-driven thrusters, and the [instruments] table.
_TOP_OPTIONAL = {"description", "attitude", "supply", "instruments"}
_GROUPS = {"body": Body, "drag": Drag}


def table_schema(cls) -> dict[str, Any]:
    """The keys a table of ``cls`` must have, in file order: ``{key: (shape, rule)}``, and
    ``"str"`` for a name."""
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, Any] = {"name": "str"} if "name" in names else {}
    out.update({f.name: spec(f) for f in coefficient_fields(cls) if not f.metadata["optional"]})
    return out


def _optional_schema(cls) -> dict[str, tuple]:
    """The optional coefficient keys of ``cls``: ``{key: (shape, rule)}``."""
    return {f.name: spec(f) for f in coefficient_fields(cls) if f.metadata["optional"]}


def _spec_of(cls, key: str) -> tuple:
    return next(spec(f) for f in coefficient_fields(cls) if f.name == key)


def _shape_of(value) -> tuple[int, ...] | None:
    """Shape of a nested list of numbers, or None if ragged / not numeric."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return ()
    if isinstance(value, list):
        if not value:
            return (0,)
        shapes = [_shape_of(v) for v in value]
        if any(s is None for s in shapes) or any(s != shapes[0] for s in shapes):
            return None
        return (len(value), *shapes[0])
    return None


def _check_array(where: str, key: str, value, shape, rule) -> np.ndarray:
    got = _shape_of(value)
    if got is None:
        raise VehicleError(f"{where}{key}: expected numbers of shape {list(shape)}, got {value!r}")
    if got != tuple(shape):
        raise VehicleError(
            f"{where}{key}: wrong shape, expected {list(shape) or 'a number'}, got {list(got)}"
        )
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise VehicleError(f"{where}{key}: non-finite value {value!r}")
    if rule == POSITIVE and not np.all(arr > 0):
        raise VehicleError(f"{where}{key}: must be > 0, got {value!r}")
    if rule == NON_NEGATIVE and not np.all(arr >= 0):
        raise VehicleError(f"{where}{key}: must be >= 0, got {value!r}")
    if rule == INERTIA:
        if not np.allclose(arr, arr.T, rtol=1e-9, atol=1e-12):
            raise VehicleError(f"{where}{key}: must be symmetric, got {value!r}")
        if not np.all(np.diag(arr) > 0):
            raise VehicleError(f"{where}{key}: diagonal moments must be > 0, got {value!r}")
        lam = np.linalg.eigvalsh(arr)
        if not np.all(lam > 0):
            raise VehicleError(f"{where}{key}: must be positive definite, got {value!r}")
        if lam[2] > (lam[0] + lam[1]) * (1 + 1e-6):
            raise VehicleError(f"{where}{key}: no rigid body has these principal moments "
                               f"({lam[0]:.6g}, {lam[1]:.6g}, {lam[2]:.6g} kg m^2): the largest "
                               "must not exceed the sum of the other two")
    if rule == FRACTION and not np.all((arr >= 0) & (arr < 1)):
        raise VehicleError(f"{where}{key}: must be in [0, 1), got {value!r}")
    if rule == DIRECTION:
        big = float(np.max(np.abs(arr)))  # scaled first: the norm of (1e300, 0, 0) is not inf
        norm = big * float(np.linalg.norm(arr / big)) if big > 0 else 0.0
        if not norm > 1e-9:
            raise VehicleError(f"{where}{key}: zero-length thruster direction {value!r}")
        arr = arr / big / (norm / big)
    return arr


def _check_keys(where: str, table: Mapping, schema: Mapping, optional: Iterable[str] = ()) -> None:
    if not isinstance(table, Mapping):
        raise VehicleError(f"{where.rstrip('.')}: expected a table, got {table!r}")
    missing = [k for k in schema if k not in table]
    if missing:
        raise VehicleError(f"{where}{missing[0]}: missing required key")
    unknown = [k for k in table if k not in schema and k not in optional]
    if unknown:
        raise VehicleError(
            f"{where}{unknown[0]}: unknown key (expected one of {', '.join(schema)})"
        )


def _check_str(where: str, key: str, value) -> str:
    if not isinstance(value, str) or not value.strip():
        raise VehicleError(f"{where}{key}: expected a non-empty string, got {value!r}")
    return value


def _build_group(cls, where: str, table: Mapping):
    """A part (``cls``) from its table: the required keys and any optional ones it has."""
    schema, optional = table_schema(cls), _optional_schema(cls)
    _check_keys(where, table, schema, optional)
    kwargs = {}
    for key, rules in schema.items():
        if rules == "str":
            kwargs[key] = _check_str(where, key, table[key])
        else:
            kwargs[key] = jnp.asarray(_check_array(where, key, table[key], *rules))
    for key, rules in optional.items():
        if key in table:
            kwargs[key] = jnp.asarray(_check_array(where, key, table[key], *rules))
    return cls(**kwargs)


def _parse_instruments(pre: str, raw) -> Instruments:
    """The optional ``[instruments]`` table: every key optional (at the CG, aligned)."""
    where = f"{pre}[instruments]."
    if not isinstance(raw, Mapping):
        raise VehicleError(f"{pre}instruments: expected a table [instruments], got {raw!r}")
    known = [f.name for f in dataclasses.fields(Instruments)]
    unknown = [k for k in raw if k not in known]
    if unknown:
        raise VehicleError(f"{where}{unknown[0]}: unknown key (expected one of "
                           f"{', '.join(known)})")
    values = {}
    for f in coefficient_fields(Instruments):
        fill = f.metadata.get("fill")
        if f.name in raw or fill is not None:
            value = raw[f.name] if f.name in raw else np.full(spec(f)[0], fill).tolist()
            values[f.name] = jnp.asarray(_check_array(where, f.name, value, *spec(f)))
    if "time_offset" in raw:
        dt = float(_check_array(where, "time_offset", raw["time_offset"], (), ANY))
        if abs(dt) > 10.0:
            raise VehicleError(f"{where}time_offset: {dt:g} s: expected a stamp delay within "
                               "+-10 s")
        values["time_offset"] = dt
    return Instruments(**values)


def _parse_options(pre: str, data: Mapping) -> dict:
    """The optional top-level keys: attitude chart, supply voltage, instruments."""
    out = {}
    if "attitude" in data:
        chart = data["attitude"]
        if chart not in ATTITUDES:
            raise VehicleError(f"{pre}attitude: expected one of {', '.join(map(repr, ATTITUDES))}"
                               f", got {chart!r}")
        out["attitude"] = chart
    if "supply" in data:
        out["supply"] = jnp.asarray(
            _check_array(pre, "supply", data["supply"], *_spec_of(Vehicle, "supply")))
    if "instruments" in data:
        out["instruments"] = _parse_instruments(pre, data["instruments"])
    return out


def parse_vehicle(data: Mapping[str, Any], source: str = "<vehicle>") -> Vehicle:
    """Validate a parsed vehicle TOML document and build the :class:`Vehicle`.

    Args:
        data: the document as ``tomllib`` returns it.
        source: the file name used in error messages.

    Raises:
        VehicleError: naming ``source`` and the offending key.
    """
    pre = f"{source}: "
    top_schema = table_schema(Vehicle)
    _check_keys(pre, data, dict(top_schema, body=None, drag=None, thrusters=None), _TOP_OPTIONAL)
    name = _check_str(pre, "name", data["name"])
    if not isinstance(data.get("description", ""), str):
        raise VehicleError(f"{pre}description: expected a string, got {data['description']!r}")
    top = {k: jnp.asarray(_check_array(pre, k, data[k], *rules))
           for k, rules in top_schema.items() if rules != "str"}
    groups = {key: _build_group(cls, f"{pre}[{key}].", data[key]) for key, cls in _GROUPS.items()}
    options = _parse_options(pre, data)
    thrusters = parse_thrusters(data["thrusters"], source)
    return Vehicle(name=name, thrusters=thrusters, **top, **groups, **options)


THRUSTER_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")  # what a thruster file may call one


def _thruster_groups() -> dict[str, list[dataclasses.Field]]:
    """The optional thruster keys by group (``reverse``, ``esc``, ``esc_start``), file order."""
    groups: dict[str, list] = {}
    for f in coefficient_fields(Thruster):
        if f.metadata["optional"]:
            groups.setdefault(f.metadata["group"], []).append(f)
    return groups


def _parse_thruster(table: Mapping, where: str) -> Thruster:
    """One ``[[thrusters]]`` table: the required keys, then each optional group it has (its
    missing keys filled in), then the ESC's consistency."""
    groups = _thruster_groups()
    optional = {f.name for fs in groups.values() for f in fs}
    th = _build_group(Thruster, where, {k: v for k, v in table.items() if k not in optional})
    extra = {}
    for fs in groups.values():
        if not any(f.name in table for f in fs):
            continue
        for f in fs:
            fill = f.metadata["fill"]
            if f.name in table:
                value = _check_array(where, f.name, table[f.name], *spec(f))
            elif isinstance(fill, str):
                value = np.asarray(getattr(th, fill))
            else:
                value = np.asarray(fill)
            extra[f.name] = jnp.asarray(value)
    th = dataclasses.replace(th, **extra) if extra else th
    if th.esc_start_voltage is not None and th.esc_deadband is None:
        raise VehicleError(f"{where}esc_start_voltage: needs the ESC keys (esc_deadband, "
                           "...): a thruster driven by voltages has no ESC")
    if (th.esc_start_voltage is not None
            and not float(th.esc_start_deadband) < float(th.esc_span)):
        raise VehicleError(f"{where}esc_start_deadband: {float(th.esc_start_deadband):g} us "
                           f"is not below esc_span ({float(th.esc_span):g} us)")
    if th.esc_deadband is not None and not float(th.esc_deadband) < float(th.esc_span):
        raise VehicleError(f"{where}esc_deadband: {float(th.esc_deadband):g} us is not below "
                           f"esc_span ({float(th.esc_span):g} us): no pulse would give "
                           "any output")
    return th


def parse_thrusters(raw: Any, source: str = "<vehicle>") -> tuple[Thruster, ...]:
    """Validate the ``[[thrusters]]`` array of a parsed document (vehicle-file rules).

    Args:
        raw: ``data["thrusters"]`` as ``tomllib`` returns it.
        source: the file name used in error messages.

    Raises:
        VehicleError: naming ``source``, the thruster (number and name) and the key.
    """
    pre = f"{source}: "
    if not isinstance(raw, list) or not all(isinstance(t, Mapping) for t in raw):
        raise VehicleError(f"{pre}thrusters: expected an array of tables [[thrusters]]")
    thrusters = []
    for k, table in enumerate(raw):
        label = table.get("name") if isinstance(table.get("name"), str) else None
        thrusters.append(_parse_thruster(table, f"{pre}[[thrusters]] #{k + 1}"
                                                f"{f' ({label})' if label else ''}."))
    names = [t.name for t in thrusters]
    for k, n in enumerate(names):
        if names.index(n) != k:
            raise VehicleError(f"{pre}[[thrusters]] #{k + 1}.name: duplicate thruster name {n!r}")
        if not THRUSTER_NAME.fullmatch(n):
            raise VehicleError(
                f"{pre}[[thrusters]] #{k + 1}.name: {n!r} must be letters, digits, '_' or '-'"
            )
    return tuple(thrusters)


_BUILTIN = {"auviking": "auviking.toml", "auviking-calibrated": "auviking-calibrated.toml",
            "t200-box": "t200-box.toml", "bluerov2-heavy": "bluerov2-heavy.toml"}


def builtin_vehicles() -> dict[str, Path]:
    """Names accepted wherever a vehicle path is expected, and the shipped files."""
    base = resources.files("auvjax") / "data"
    return {k: Path(str(base / v)) for k, v in _BUILTIN.items() if (base / v).is_file()}


def load_vehicle(path: str | os.PathLike) -> Vehicle:
    """Read and validate a vehicle TOML file, or a builtin name (``auviking``).

    Raises:
        VehicleError: for an unreadable file, TOML syntax errors and every schema violation,
            naming the file and the key.
    """
    text_path = str(path)
    builtins = builtin_vehicles()
    if text_path.lower() in builtins:
        path = builtins[text_path.lower()]
    path = Path(path)
    try:
        raw = read_input(path)
    except OSError as exc:
        hint = f" (builtin names: {', '.join(builtins)})" if not path.suffix else ""
        raise VehicleError(f"{path}: cannot read vehicle file: {exc.strerror}{hint}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise VehicleError(f"{path}: TOML syntax error: {exc}") from None
    return parse_vehicle(data, str(path))


def load_thrusters(path: str | os.PathLike) -> tuple[Thruster, ...]:
    """Read a thrusters file: ``[[thrusters]]`` tables in the vehicle-file format, nothing else.

    The file holds one or more ``[[thrusters]]`` tables (and optionally a free-text
    ``description``); each is validated by the same rules as in a vehicle file.

    Raises:
        VehicleError: for an unreadable file, TOML syntax errors, other top-level keys, no
            thrusters, and every schema violation, naming the file and the key.
    """
    path = Path(path)
    try:
        raw = read_input(path)
    except OSError as exc:
        raise VehicleError(f"{path}: cannot read thrusters file: {exc.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise VehicleError(f"{path}: TOML syntax error: {exc}") from None
    unknown = [k for k in data if k not in ("thrusters", "description")]
    if unknown:
        raise VehicleError(
            f"{path}: {unknown[0]}: unknown key (a thrusters file holds only [[thrusters]] tables)"
        )
    if not data.get("thrusters"):
        raise VehicleError(f"{path}: thrusters: no [[thrusters]] tables")
    return parse_thrusters(data["thrusters"], str(path))


# --------------------------------------------------------------------------------------------
# --------------------------------------------------------------------------------------------
# Writer


def _fmt(x) -> str:
    x = float(x)
    return repr(x) if math.isfinite(x) else "nan"


def _fmt_array(a) -> str:
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return _fmt(a)
    return "[" + ", ".join(_fmt_array(b) for b in a) + "]"


def dump_vehicle(
    vehicle: Vehicle, comments: Mapping[str, str] | None = None, header: str = ""
) -> str:
    """The vehicle as TOML text in the layout of ``formats.md``.

    Args:
        vehicle: an unbatched vehicle (every leaf of its schema shape).
        comments: optional ``{key path: text}`` written as end-of-line comments, with paths
            like ``body.mass``, ``drag.cd`` or ``thrusters.port.gamma``.
        header: optional text written as leading ``#`` comment lines.
    """
    comments = dict(comments or {})

    def line(key, value, path):
        text = f"{key} = {value}"
        note = comments.get(path)
        return f"{text}   # {one_line(note)}" if note else text

    out = [f"# {one_line(h)}" if h else "#" for h in header.splitlines()] if header else []
    out.append(line("name", _toml_str(vehicle.name), "name"))
    out.append(line("rho", _fmt(vehicle.rho), "rho"))
    out.append(line("g", _fmt(vehicle.g), "g"))
    if vehicle.attitude != "euler":
        out.append(line("attitude", _toml_str(vehicle.attitude), "attitude"))
    if vehicle.supply is not None:
        out.append(line("supply", _fmt(vehicle.supply), "supply"))
    for group in ("body", "drag", "instruments"):
        obj = getattr(vehicle, group)
        if obj is None:
            continue
        out += ["", f"[{group}]"]
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if value is not None and not (f.name == "time_offset" and value == 0.0):
                out.append(line(f.name, _fmt_array(value), f"{group}.{f.name}"))
    out.append(dump_thrusters(vehicle.thrusters, comments).rstrip("\n"))
    return "\n".join(out) + "\n"


def dump_thrusters(thrusters, comments: Mapping[str, str] | None = None,
                   header: str = "") -> str:
    """``[[thrusters]]`` tables as TOML text (the vehicle-file layout; optional keys only where
    the thruster has them): a thruster file for :func:`load_thrusters`.

    ``comments``: ``{"thrusters.<name>.<key>": text}`` end-of-line comments.
    """
    comments = dict(comments or {})
    out = [f"# {one_line(h)}" if h else "#" for h in header.splitlines()] if header else []

    def line(key, value, path):
        text = f"{key} = {value}"
        note = comments.get(path)
        return f"{text}   # {one_line(note)}" if note else text

    for t in thrusters:
        out += ["", "[[thrusters]]", line("name", _toml_str(t.name), f"thrusters.{t.name}.name")]
        for f in dataclasses.fields(t):
            if f.name != "name" and getattr(t, f.name) is not None:
                out.append(
                    line(f.name, _fmt_array(getattr(t, f.name)), f"thrusters.{t.name}.{f.name}")
                )
    return "\n".join(out) + "\n"


def _toml_str(s: str) -> str:
    return toml_string(s)


def save_vehicle(vehicle: Vehicle, path: str | os.PathLike, **kwargs) -> None:
    """Write :func:`dump_vehicle` output atomically (temporary file, then rename).

    Raises:
        VehicleError: the vehicle breaks the rules :func:`load_vehicle` applies
            (:func:`check_vehicle`); nothing is written, so no file is ever saved that
            loading it would refuse.
    """
    from auvjax.io import atomic_write_text

    check_vehicle(vehicle, f"{path} (not written)")
    atomic_write_text(path, dump_vehicle(vehicle, **kwargs))




def check_vehicle(vehicle: Vehicle, where: str = "vehicle") -> None:
    """Check a whole (unbatched) vehicle by the rules :func:`load_vehicle` applies to a file.

    For vehicles made in code (fitted, optimised, overridden): every leaf of its schema shape,
    finite, with its sign; the inertia symmetric positive definite; thruster directions
    non-zero. A vehicle that passes can be written and loaded back.

    Raises:
        VehicleError: ``where: group.key: what is wrong`` (e.g. ``fitted vehicle: drag.cd:
            must be >= 0, got [-0.2, 1.07, 1.07]``).
    """
    pre = f"{where}: "
    all_leaves = leaves(vehicle)
    fluid, rest = all_leaves[:2], all_leaves[2:]  # rho and g (Vehicle's first coefficients)

    def check(lf) -> None:
        value = leaf_value(vehicle, lf)
        if value is not None:
            _check_array(pre, lf.prefix, np.asarray(value, np.float64).tolist(), lf.shape, lf.rule)

    for lf in fluid:
        check(lf)
    if vehicle.attitude not in ATTITUDES:
        raise VehicleError(f"{pre}attitude: expected one of {', '.join(ATTITUDES)}, got "
                           f"{vehicle.attitude!r}")
    for lf in rest:
        check(lf)
