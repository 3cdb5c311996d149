"""Scenarios from YAML: plant, initial state, set point, disturbance, horizon, controllers.

A scenario file (``config/scenarios/<name>.yaml``) is the single source of truth for a run; the
core builds a :class:`~.closed_loop.ClosedLoop` per controller from it. Every field is checked and
an error names the file and the field.
"""

from __future__ import annotations

import copy
import numbers
import os
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .closed_loop import ClosedLoop
from .compensator import synthesize_compensator
from .controllers import EGESOBC, EGESOSMC, GESOBC, LESOSMC, Controller, equivalent_state_feedback
from .errors import ConfigurationError, DesignError, as_finite_float, as_matrix
from .observer import ExtendedStateObserver
from .placement import state_feedback_gain
from .plant import InternalDisturbance, LinearPlant, Saturation, preset
from .profiles import profile_from_dict
from .simulation import SIMULATION_MODES
from .surface import SlidingSurface, explicit_surface, output_surface
from .uncertainty import Uncertainty, parse_uncertainty
from .zeros import disturbance_order

CONTROLLER_TYPES = ("gesobc", "egesobc", "lesosmc", "proposed")
_TOP_KEYS = {
    "name",
    "description",
    "plant",
    "initial_state",
    "setpoint",
    "disturbance",
    "horizon",
    "step",
    "mode",
    "transient_end",
    "controllers",
    "uncertainty",
}
_CONTROLLER_KEYS = {
    "gesobc": {"type", "label", "state_feedback", "observer"},
    "egesobc": {"type", "label", "state_feedback", "observer", "compensator", "disturbance_derivative"},
    "lesosmc": {"type", "label", "surface", "k_s", "eta", "switching", "boundary_layer", "observer"},
    "proposed": {
        "type",
        "label",
        "surface",
        "k_s",
        "alpha",
        "reaching_phase_elimination",
        "disturbance_derivative",
        "observer",
    },
}


def _check_keys(spec: object, allowed: set[str], where: str) -> Mapping[str, Any]:
    if not isinstance(spec, Mapping):
        raise ConfigurationError(f"{where}: expected a mapping, got {type(spec).__name__}")
    extra = set(spec) - allowed
    if extra:
        raise ConfigurationError(f"{where}: unknown field(s) {sorted(extra)} (allowed: {sorted(allowed)})")
    return spec


def _prefixed(where: str, message: str) -> str:
    """``message`` (a field relative to one controller spec) prefixed with ``where``.

    The design code names the controller spec itself ``controller`` (``controller: ...``,
    ``controller.state_feedback: ...``); that name is replaced by ``where``.
    """
    for head in ("controller:", "controller."):
        if message.startswith(head):
            message = message[len("controller") :]
            break
    else:
        message = f".{message}"
    return f"{where}{message}"


def scenario_dirs() -> list[Path]:
    """Where scenario names are looked up, in order.

    ``$EGESO_SCENARIO_PATH`` (colon-separated), the source tree's ``config/scenarios``, the
    installed ``share/egeso_smc_ros/config/scenarios`` under the ament prefixes and sys.prefix.
    """
    dirs = [Path(p) for p in os.environ.get("EGESO_SCENARIO_PATH", "").split(":") if p]
    dirs.append(Path(__file__).resolve().parents[2] / "config" / "scenarios")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":") if p]
    for prefix in [*prefixes, sys.prefix]:
        dirs.append(Path(prefix) / "share" / "egeso_smc_ros" / "config" / "scenarios")
    return dirs


def find_scenario(name_or_path: str | os.PathLike[str]) -> Path:
    """Resolve a scenario name (``slfm``) or a path to a YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise ConfigurationError(f"scenario: file {p} not found")
        return p
    for d in scenario_dirs():
        candidate = d / f"{name_or_path}.yaml"
        if candidate.is_file():
            return candidate
    known = sorted({f.stem for d in scenario_dirs() if d.is_dir() for f in d.glob("*.yaml")})
    raise ConfigurationError(f"scenario: unknown {str(name_or_path)!r} (known: {', '.join(known)})")


@dataclass
class Scenario:
    """A parsed scenario: the plant, the run set-up and the raw controller specs."""

    name: str
    description: str
    plant: LinearPlant
    saturation: Saturation
    x0: np.ndarray
    setpoint_spec: Any
    disturbance_spec: Any
    horizon: float
    step: float
    mode: str
    transient_end: float | None
    controllers: dict[str, Mapping[str, Any]]
    source: str
    #: The parsed ``uncertainty:`` of a robustness sweep (None without one); its ``spec`` is the
    #: raw mapping. The controllers are designed on ``plant``, the nominal model, only.
    uncertainty: Uncertainty | None = None

    def controller_spec(self, key: str) -> Mapping[str, Any]:
        try:
            return self.controllers[key]
        except KeyError:
            known = ", ".join(self.controllers)
            raise ConfigurationError(f"{self.source}: unknown controller {key!r} (known: {known})") from None

    def label(self, key: str) -> str:
        """Display name of a controller (its ``label``, e.g. the paper's row name)."""
        return str(self.controller_spec(key).get("label", key))

    def build_loop(self, key: str) -> ClosedLoop:
        """Design the observer and controller ``key`` and assemble the closed loop."""
        spec = self.controller_spec(key)
        where = f"{self.source}: controllers.{key}"
        try:
            observer, controller, x_hat0 = build_controller(self.plant, self.saturation, spec)
        except (ConfigurationError, DesignError) as exc:
            raise type(exc)(_prefixed(where, str(exc))) from None
        return ClosedLoop(
            plant=self.plant,
            observer=observer,
            controller=controller,
            setpoint=profile_from_dict(self.setpoint_spec, f"{self.source}: setpoint"),
            disturbance=profile_from_dict(self.disturbance_spec, f"{self.source}: disturbance"),
            x0=self.x0,
            x_hat0=x_hat0,
        )


def parse_plant(spec: object, where: str = "plant") -> tuple[LinearPlant, Saturation]:
    """Plant from ``{preset: name}`` or explicit matrices, plus its ``saturation``."""
    spec = _check_keys(
        spec, {"preset", "A", "Bu", "Bf", "C", "internal_disturbance", "state_names", "saturation"}, where
    )
    sat_spec = spec.get("saturation")
    if sat_spec is None:
        saturation = Saturation()
    else:
        sat_spec = _check_keys(sat_spec, {"lower", "upper"}, f"{where}.saturation")
        bounds = {
            key: as_finite_float(sat_spec[key], f"{where}.saturation.{key}") if key in sat_spec else default
            for key, default in (("lower", -np.inf), ("upper", np.inf))
        }
        saturation = Saturation(bounds["lower"], bounds["upper"])
    if "preset" in spec:
        clash = {"A", "Bu", "Bf", "C"} & set(spec)
        if clash:
            raise ConfigurationError(f"{where}: give either 'preset' or matrices, not both ({sorted(clash)})")
        return preset(str(spec["preset"])), saturation
    missing = [k for k in ("A", "Bu", "Bf", "C") if k not in spec]
    if missing:
        raise ConfigurationError(f"{where}: missing {missing} (or give a 'preset')")
    internal = spec.get("internal_disturbance") or {}
    internal = _check_keys(internal, {"function", "state", "gain"}, f"{where}.internal_disturbance")
    state = internal.get("state", 0)
    if not isinstance(state, numbers.Integral) or isinstance(state, bool):
        raise ConfigurationError(
            f"{where}.internal_disturbance.state: expected an integer state index, got {state!r}"
        )
    names = spec.get("state_names", [])
    if not isinstance(names, (list, tuple)) or not all(isinstance(name, str) for name in names):
        raise ConfigurationError(f"{where}.state_names: expected a list of strings, got {names!r}")
    plant = LinearPlant(
        A=spec["A"],
        Bu=spec["Bu"],
        Bf=spec["Bf"],
        C=spec["C"],
        internal=InternalDisturbance(
            str(internal.get("function", "none")),
            int(state),
            as_finite_float(internal.get("gain", 1.0), f"{where}.internal_disturbance.gain"),
        ),
        state_names=tuple(names),
    )
    return plant, saturation


def _state_feedback(plant: LinearPlant, spec: object, where: str) -> np.ndarray:
    spec = _check_keys(spec, {"gain", "poles", "surface", "k_s"}, where)
    given = [k for k in ("gain", "poles", "surface") if k in spec]
    if len(given) != 1:
        raise ConfigurationError(f"{where}: give exactly one of gain, poles, surface (+ k_s)")
    if "gain" in spec:
        return as_matrix(spec["gain"], f"{where}.gain", (1, plant.n))[0]
    if "poles" in spec:
        try:
            return state_feedback_gain(plant.A, plant.Bu, spec["poles"])[0]
        except (ConfigurationError, DesignError) as exc:
            # placement names the field "controller.poles"; here it is <where>.poles.
            message = str(exc).replace("controller.poles", f"{where}.poles", 1)
            raise type(exc)(message) from None
    if "k_s" not in spec:
        raise ConfigurationError(f"{where}.k_s: missing (needed with 'surface')")
    surface = _surface(plant, spec["surface"], f"{where}.surface")
    return equivalent_state_feedback(plant, surface, as_finite_float(spec["k_s"], f"{where}.k_s"))


def _surface(plant: LinearPlant, spec: object, where: str) -> SlidingSurface:
    spec = _check_keys(spec, {"c1", "c", "c_d"}, where)
    if "c1" in spec:
        if "c" in spec:
            raise ConfigurationError(f"{where}: give either c1 (output form) or c and c_d")
        return output_surface(plant, spec["c1"])
    if "c" not in spec:
        raise ConfigurationError(f"{where}: give c1 (output form) or c and c_d")
    return explicit_surface(plant, spec["c"], spec.get("c_d", 0.0))


def _observer(
    plant: LinearPlant, spec: object, default_k_d: str | int, where: str
) -> tuple[ExtendedStateObserver, str | np.ndarray]:
    spec = _check_keys(spec, {"k_d", "poles", "gain", "initial_state", "measurement_hold"}, where)
    k_d_spec = spec.get("k_d", default_k_d)
    with warnings.catch_warnings():
        # The Assumption-2 warning matters only where eq. 8 decides k_d.
        if k_d_spec != "auto":
            warnings.simplefilter("ignore")
        order = disturbance_order(
            plant.A, plant.Bu, plant.Bf, plant.C, None if k_d_spec == "auto" else k_d_spec
        )
    k_d = order.k_d
    ng = plant.n + 1 + k_d
    poles = spec.get("poles")
    if isinstance(poles, (int, float)) and not isinstance(poles, bool):
        poles = [poles] * ng  # one number: every pole there, as the paper's "all at -5"
    observer = ExtendedStateObserver(
        plant,
        k_d,
        poles=poles,
        gain=spec.get("gain"),
        measurement_hold=str(spec.get("measurement_hold", "zoh")),
    )
    init = spec.get("initial_state", "zero")
    x_hat0: str | np.ndarray
    if isinstance(init, str):
        if init not in ("zero", "output"):
            raise ConfigurationError(
                f"{where}.initial_state: unknown {init!r} (known: zero, output, or a list)"
            )
        x_hat0 = init  # "output" is resolved from the first measurement y(0)
    else:
        x_hat0 = as_matrix(init, f"{where}.initial_state", (plant.n, 1))[:, 0]
    return observer, x_hat0


def build_controller(
    plant: LinearPlant, saturation: Saturation, spec: Mapping[str, Any]
) -> tuple[ExtendedStateObserver, Controller, str | np.ndarray]:
    """Observer, controller and x-hat(0) from one controller spec (see the scenario files).

    Errors name the field relative to the spec (``k_s: ...``), the spec itself as
    ``controller`` (``controller: unknown field(s) ...``).
    """
    if not isinstance(spec, Mapping):
        raise ConfigurationError(f"controller: expected a mapping, got {type(spec).__name__}")
    kind = spec.get("type")
    if kind not in CONTROLLER_TYPES:
        known = ", ".join(CONTROLLER_TYPES)
        raise ConfigurationError(f"type: unknown controller type {kind!r} (known: {known})")
    _check_keys(spec, _CONTROLLER_KEYS[kind], "controller")
    default_k_d: str | int = "auto" if kind in ("egesobc", "proposed") else 0
    observer, x_hat0 = _observer(plant, spec.get("observer", {}), default_k_d, "observer")
    reading = str(spec.get("disturbance_derivative", "estimate_rate"))
    controller: Controller
    if kind in ("gesobc", "egesobc"):
        if "state_feedback" not in spec:
            raise ConfigurationError("state_feedback: missing")
        Kx = _state_feedback(plant, spec["state_feedback"], "state_feedback")
        if kind == "gesobc":
            controller = GESOBC(plant, Kx, saturation)
        else:
            comp_spec = _check_keys(spec.get("compensator", {}), {"remainder", "damping"}, "compensator")
            comp = synthesize_compensator(
                plant,
                Kx,
                str(comp_spec.get("remainder", "exact")),
                as_finite_float(comp_spec.get("damping", 0.7), "compensator.damping"),
            )
            controller = EGESOBC(plant, Kx, comp, saturation, reading)
    else:
        for key in ("surface", "k_s"):
            if key not in spec:
                raise ConfigurationError(f"{key}: missing")
        surface = _surface(plant, spec["surface"], "surface")
        if kind == "lesosmc":
            controller = LESOSMC(
                plant,
                surface,
                spec["k_s"],
                spec.get("eta", 0.0),
                str(spec.get("switching", "sign")),
                spec.get("boundary_layer", 0.05),
                saturation,
            )
        else:
            if "alpha" not in spec:
                raise ConfigurationError("alpha: missing")
            elimination = spec.get("reaching_phase_elimination", True)
            if not isinstance(elimination, (bool, np.bool_)):
                raise ConfigurationError(
                    f"reaching_phase_elimination: expected a boolean (true or false), got {elimination!r}"
                )
            controller = EGESOSMC(
                plant,
                surface,
                spec["k_s"],
                spec["alpha"],
                bool(elimination),
                saturation,
                reading,
            )
    return observer, controller, x_hat0


def parse_scenario(data: object, source: str = "scenario") -> Scenario:
    """Check and parse a scenario mapping (the content of a scenario YAML file)."""
    data = _check_keys(data, _TOP_KEYS, source)
    for key in ("plant", "horizon", "controllers"):
        if key not in data:
            raise ConfigurationError(f"{source}: {key}: missing")
    try:
        plant, saturation = parse_plant(data["plant"])
    except ConfigurationError as exc:
        raise ConfigurationError(f"{source}: {exc}") from None
    x0 = as_matrix(data.get("initial_state", [0.0] * plant.n), f"{source}: initial_state", (plant.n, 1))[:, 0]
    horizon = as_finite_float(data["horizon"], f"{source}: horizon")
    step = as_finite_float(data.get("step", 1e-3), f"{source}: step")
    if horizon <= 0 or step <= 0 or step > horizon:
        raise ConfigurationError(f"{source}: horizon and step must be positive with step <= horizon")
    mode = data.get("mode", "continuous")
    if mode not in SIMULATION_MODES:
        raise ConfigurationError(f"{source}: mode: unknown {mode!r} (known: {', '.join(SIMULATION_MODES)})")
    transient_end = data.get("transient_end")
    if transient_end is not None:
        transient_end = as_finite_float(transient_end, f"{source}: transient_end")
    controllers = data["controllers"]
    if not isinstance(controllers, Mapping) or not controllers:
        raise ConfigurationError(f"{source}: controllers: expected a non-empty mapping")
    # Parse the profiles now so that a bad one fails at load time, not mid-run.
    profile_from_dict(data.get("setpoint"), f"{source}: setpoint")
    profile_from_dict(data.get("disturbance"), f"{source}: disturbance")
    uncertainty = None
    if data.get("uncertainty") is not None:
        try:
            uncertainty = parse_uncertainty(data["uncertainty"], plant, step, horizon)
        except ConfigurationError as exc:
            raise ConfigurationError(f"{source}: {exc}") from None
    return Scenario(
        name=str(data.get("name", Path(source).stem)),
        description=str(data.get("description", "")),
        plant=plant,
        saturation=saturation,
        x0=x0,
        setpoint_spec=data.get("setpoint"),
        disturbance_spec=data.get("disturbance"),
        horizon=horizon,
        step=step,
        mode=mode,
        transient_end=transient_end,
        controllers={str(k): v for k, v in controllers.items()},
        source=source,
        uncertainty=uncertainty,
    )


def load_scenario(name_or_path: str | os.PathLike[str]) -> Scenario:
    """Load and check a scenario by name (``example1``, ``example2``, ``slfm``) or path."""
    path = find_scenario(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigurationError(f"{path}: malformed YAML{where}") from None
    return parse_scenario(data, str(path))


def tuned_spec(spec: Mapping[str, Any], gains: Mapping[str, Any]) -> dict[str, Any]:
    """The controller spec with tuning gains replaced: ``c1``, ``c`` and ``c_d`` go into its
    ``surface``, the others (``k_s``, ``alpha``, ``eta``) at the top level."""
    out = copy.deepcopy(dict(spec))
    for name, value in gains.items():
        if name in ("c1", "c", "c_d"):
            out["surface"] = {**out.get("surface", {}), name: value}
        else:
            out[name] = value
    return out
