"""The readings a calibration searches: ``calibration.space``
(``conf/experiment/calibration.yaml``).

Each entry is one reading the paper leaves open, with its ``default`` (today's method, the first
trial) and one of

- ``choices: [...]`` with a config ``key`` (or an ``override`` with ``{value}`` in it);
- ``int: [low, high]`` (``step``, default 1) or ``float: [low, high]`` (``step``), likewise;
- ``options: {name: [override, ...]}``: named sets of overrides (readings that set several keys
  together, e.g. ``qlearning.num_envs`` beyond 4 only with averaged updates).

``curricula: [on]`` applies an entry to the curriculum-on jobs only (a curriculum's ``n_e`` means
nothing without one). In a config file such a value is ``${ffrepro.with_cl:<with CL>,<without>}``
(:func:`with_cl`), as the report's ``reading/best.yaml`` writes it.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf


class SpaceError(ValueError):
    """A space entry that cannot be searched; the message names the key."""


@dataclass(frozen=True)
class Reading:
    name: str  # its name in calibration.space (Optuna's parameter name)
    kind: str  # choices | int | float | options
    values: tuple  # choices or option names; (low, high, step) for int and float
    default: object
    override: str  # ``key={value}`` (unused by options)
    options: dict[str, tuple[str, ...]] | None = None
    curricula: tuple[str, ...] = ("off", "on")  # the jobs it applies to

    def distribution(self):
        from optuna.distributions import (
            CategoricalDistribution,
            FloatDistribution,
            IntDistribution,
        )

        if self.kind in ("choices", "options"):
            return CategoricalDistribution(list(self.values))
        low, high, step = self.values
        if self.kind == "int":
            return IntDistribution(low, high, step=step)
        return FloatDistribution(low, high, step=step)

    def overrides(self, value, curriculum: str | None = None) -> list[str]:
        """Its overrides at ``value`` (none for a job of a curriculum it does not apply to)."""
        if curriculum is not None and curriculum not in self.curricula:
            return []
        if self.kind == "options":
            return list(self.options[value])
        return [self.override.replace("{value}", text(value))]


def text(value) -> str:
    """A value as an override writes it (``true``, ``0.1``, ``[1,2]``)."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return repr(round(value, 10))
    return str(value)


def readings(space: DictConfig) -> list[Reading]:
    out = []
    for name, spec in space.items():
        where = f"calibration.space.{name}"
        if not isinstance(spec, DictConfig):
            raise SpaceError(f"{where}: give a mapping (key:, choices: / int: / float: / "
                             "options:, default:)")  # fmt: skip
        kinds = [k for k in ("choices", "int", "float", "options") if spec.get(k) is not None]
        if len(kinds) != 1:
            raise SpaceError(f"{where}: give exactly one of choices, int, float, options")
        kind = kinds[0]
        if "default" not in spec:
            raise SpaceError(f"{where}.default: missing (the method's value, the first trial)")
        default = OmegaConf.to_container(spec, resolve=True)["default"]
        key, override = spec.get("key"), spec.get("override")
        if kind != "options" and not key and not override:
            raise SpaceError(f"{where}: give the config key it sets (key:) or an override")
        override = override or f"{key}={{value}}"
        options = None
        if kind == "choices":
            values = tuple(OmegaConf.to_container(spec.choices))
            if len(values) < 2 or len({text(v) for v in values}) != len(values):
                raise SpaceError(f"{where}.choices: give at least two distinct values")
            ok = default in values
        elif kind == "options":
            options = {str(k): tuple(str(o) for o in v) for k, v in spec.options.items()}
            values = tuple(options)
            if len(values) < 2:
                raise SpaceError(f"{where}.options: give at least two")
            ok = default in options
        else:
            bounds = list(spec[kind])
            if len(bounds) != 2 or not bounds[0] < bounds[1]:
                raise SpaceError(f"{where}.{kind}: give [low, high] with low < high")
            cast = int if kind == "int" else float
            step = spec.get("step", 1 if kind == "int" else None)
            values = (cast(bounds[0]), cast(bounds[1]), None if step is None else cast(step))
            ok = _on_grid(default, values, cast)
        if not ok:
            raise SpaceError(f"{where}.default={default!r}: not one of the values searched")
        curricula = tuple(str(c) for c in spec.get("curricula") or ("off", "on"))
        if not set(curricula) <= {"off", "on"}:
            raise SpaceError(f"{where}.curricula: {list(curricula)}: give on and/or off")
        out.append(Reading(str(name), kind, values, default, override, options, curricula))
    if not out:
        raise SpaceError("calibration.space: give at least one reading to search")
    return out


def _on_grid(value, values, cast) -> bool:
    low, high, step = values
    if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
        return False
    if step is None:
        return True
    k = (value - low) / step
    return abs(k - round(k)) < 1e-9 and (cast is float or float(value).is_integer())


def defaults(space: list[Reading]) -> dict:
    """The method's reading, as Optuna params: the search's first trial."""
    return {r.name: r.default for r in space}


def overrides(space: list[Reading], params: dict, curriculum: str | None = None) -> list[str]:
    """A trial's overrides for a job of ``curriculum`` (None: every entry's), in the space's
    order (a later entry may refine an earlier one)."""
    return [o for r in space for o in r.overrides(params[r.name], curriculum)]

