"""Declarative scenario files (TOML) -> activation programs.

A scenario names its model (a template preset or a model folder), a protocol and activation levels::

    [scenario]
    name = "vowel_a"
    template = "jaw_hyoid_tongue"     # used when no --model folder is given
    absent = ["SteH"]                 # FRANK muscles this template lacks: dropped, and reported

    [protocol]                        # seconds
    settle = 0.1                      # gravity only
    ramp_end = 0.3                    # linear ramp of every level from settle to ramp_end
    end = 0.4                         # hold

    [activations]                     # exciter group or muscle name (model.json) -> level in [0, 1]
    GGM = 0.08

Unknown names that are not declared ``absent`` are an error (a typo must not be silently dropped).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from converter.config import read_toml
from converter.errors import InputError


@dataclass(frozen=True)
class Protocol:
    settle: float = 0.1
    ramp_end: float = 0.3
    end: float = 0.4

    def scale(self, t: float) -> float:
        """Fraction of the target levels applied at time t (0 while settling, linear ramp, then 1)."""
        if t <= self.settle:
            return 0.0
        if t >= self.ramp_end:
            return 1.0
        return (t - self.settle) / (self.ramp_end - self.settle)


@dataclass
class Scenario:
    name: str
    path: Path | None
    template: str
    protocol: Protocol
    activations: dict[str, float]
    absent: tuple[str, ...] = ()
    description: str = ""
    extra: dict = field(default_factory=dict)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    data = read_toml(path, "scenario")
    head = data.get("scenario", {})
    proto = data.get("protocol", {})
    try:
        protocol = Protocol(float(proto.get("settle", 0.1)), float(proto.get("ramp_end", 0.3)), float(proto.get("end", 0.4)))
    except (TypeError, ValueError):
        raise InputError(f"{path}: [protocol] values must be numbers of seconds") from None
    if not 0 <= protocol.settle <= protocol.ramp_end <= protocol.end or protocol.end <= 0:
        raise InputError(f"{path}: [protocol] needs 0 <= settle <= ramp_end <= end and end > 0")
    acts = {}
    for name, level in data.get("activations", {}).items():
        if not isinstance(level, (int, float)) or not 0.0 <= float(level) <= 1.0:
            raise InputError(f"{path}: activation {name} = {level!r} must be a number in [0, 1]")
        acts[name] = float(level)
    return Scenario(
        name=str(head.get("name", path.stem)), path=path, template=str(head.get("template", "jaw_hyoid_tongue")),
        protocol=protocol, activations=acts, absent=tuple(head.get("absent", ())),
        description=str(head.get("description", "")),
        extra={k: v for k, v in data.items() if k not in ("scenario", "protocol", "activations")},
    )


@dataclass
class ActivationProgram:
    """Maps time to the control vector: u(t) = clip(scale(t) * sum_k level_k gains_k, 0, 1)."""

    protocol: Protocol
    target: np.ndarray  # (nu,) controls at full level
    used: dict[str, float]
    dropped: list[str]

    def controls(self, t: float) -> np.ndarray:
        return np.clip(self.protocol.scale(t) * self.target, 0.0, 1.0)


def compile_program(scenario: Scenario, index: dict, actuator_id: dict[str, int], nu: int) -> ActivationProgram:
    """Resolve a scenario's names against a model's ``model.json`` index."""
    target = np.zeros(nu)
    used, dropped = {}, []
    for name, level in scenario.activations.items():
        if name in index.get("exciters", {}):
            gains = index["exciters"][name]
        elif name in index.get("muscles", {}):
            gains = {a: 1.0 for a in index["muscles"][name]["actuators"]}
        elif name in scenario.absent:
            dropped.append(name)
            continue
        else:
            raise InputError(f"{scenario.path}: '{name}' is neither an exciter group nor a muscle of this model "
                             f"(declare it in [scenario] absent = [...] if the model lacks it)")
        for act, g in gains.items():
            target[actuator_id[act]] += g * level
        used[name] = level
    return ActivationProgram(scenario.protocol, target, used, dropped)
