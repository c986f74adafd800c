"""Campaign specification: a TOML file that lists the runs of a parameter study.

Format (documented with a commented example in docs/campaigns.md, "The spec")::

    [campaign]            name, description
    [scene]               defaults for every run: Scene fields + equilibrate
    [grid]                Cartesian product over run parameters (each value a list, or
                          {start, count[, step]} for integers)
    [[runs]]              explicit runs, each overriding [scene] (added to the grid's)
    [sampling]            tau_min, tau_max, samples: the shared grid 0, logspace(tau_min, tau_max)
    [probes]              names = [...]; one sub-table per probe with its options
    [stop]                per-run budgets: wall_time (s), collisions (pair collisions after t = 0)
    [checkpoint]          interval (s of wall time between checkpoints; 0 = every sample)

Unknown keys and bad values raise :class:`SpecError` naming the file and the key. The values of
Scene fields are checked by :class:`solver.Scene` itself when a run starts, so one impossible run
(say ``packing_fraction = 0.95``) fails on its own and the rest of the campaign goes on;
:attr:`CampaignSpec.invalid` lists such runs up front.

Tau is the reduced time of Luding (2002), Sec. 3.1: ``tau = (1 - r^2) t / (4 t_E(0))`` (in 3D
``(1 - r^2) t / (6 t_E(0))``, :meth:`solver.Scene.tau_of`). It is undefined for elastic scenes
(r = 1), which a campaign therefore refuses.

``dimension`` (2 or 3) is a Scene field like the others (grid-able, in [scene] or [[runs]]); it enters
the run id only when it is not 2, so 2D runs keep the ids they had before scenes had a dimension.
"""

from __future__ import annotations

import itertools
import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from solver.scene import Scene
from study.runid import canonical, run_id

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Scene fields (constructor arguments of :class:`solver.Scene`).
SCENE_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(Scene))
#: Per-run parameters: the Scene fields plus the equilibration length.
RUN_PARAMETERS: tuple[str, ...] = SCENE_FIELDS + ("equilibrate",)
_INT_PARAMETERS = frozenset({"n_particles", "seed", "dimension"})
_ARRAY_PARAMETERS = frozenset({"diameters", "masses"})
_SCENE_DEFAULTS = {f.name: f.default for f in fields(Scene) if f.name != "n_particles"}
#: Default elastic collisions per particle before t = 0 (the paper: "several hundreds").
DEFAULT_EQUILIBRATE = 200.0

_TOP_KEYS = {"campaign", "scene", "grid", "runs", "sampling", "probes", "stop", "checkpoint", "analysis"}


class SpecError(ValueError):
    """A campaign spec is malformed; the message names the file and the key."""


def _where(path: str, key: str) -> str:
    return f"{path}: {key}"


@dataclass(frozen=True)
class Sampling:
    """The campaign's tau grid: 0, then ``samples`` log-spaced values from tau_min to tau_max."""

    tau_min: float
    tau_max: float
    samples: int

    def grid(self) -> np.ndarray:
        """Sample times in tau ((samples + 1,) float64, starting with 0)."""
        log = np.logspace(math.log10(self.tau_min), math.log10(self.tau_max), self.samples)
        log[-1] = self.tau_max  # exact end point: it is the stop criterion
        return np.concatenate([[0.0], log])


@dataclass(frozen=True)
class Stop:
    """Per-run budgets. A run that exhausts one ends early; later samples stay NaN."""

    wall_time: float | None = None  # s
    collisions: int | None = None  # pair collisions after t = 0


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: parameters + the campaign-wide settings that shape its result."""

    label: str  # where the run comes from in the spec, e.g. "grid[3]" or "runs[1]"
    params: Mapping[str, Any]  # Scene fields (all of them) + equilibrate
    sampling: Sampling
    probes: tuple[str, ...]
    probe_options: Mapping[str, Any]
    stop: Stop = field(default_factory=Stop)
    checkpoint_interval: float = 600.0  # s
    run_id: str = ""

    def __post_init__(self):
        if not self.run_id:
            object.__setattr__(self, "run_id", run_id(self.identity()))

    @property
    def scene_params(self) -> dict:
        """Keyword arguments of :class:`solver.Scene` for this run."""
        return {k: self.params[k] for k in SCENE_FIELDS}

    @property
    def equilibrate(self) -> float:
        return float(self.params["equilibrate"])

    def scene(self) -> Scene:
        """Build (and so validate) the run's scene; raises ``ValueError`` naming a bad field."""
        return Scene(**self.scene_params)

    def tau_grid(self) -> np.ndarray:
        return self.sampling.grid()

    def identity(self) -> dict:
        """What determines the run's result (hashed into :attr:`run_id`)."""
        scene = self.scene_params
        if scene.get("dimension", 2) == 2:
            # 2D runs keep the ids they had before scenes had a dimension
            scene = {k: v for k, v in scene.items() if k != "dimension"}
        return {
            "scene": scene,
            "equilibrate": self.equilibrate,
            "sampling": {
                "tau_min": self.sampling.tau_min,
                "tau_max": self.sampling.tau_max,
                "samples": self.sampling.samples,
            },
            "probes": {"names": sorted(self.probes), "options": dict(self.probe_options)},
        }

    def expected_cost(self, tau: float | None = None) -> float:
        """Expected work in particle-collisions (2 per pair collision), used to hand out the longest
        runs first, for in-run progress and for ETAs; *tau* defaults to tau_max::

            N * (equilibrate + 4/(1 - r^2) ln(1 + tau) + 2 (1 - r^2) tau)     (3D: 6/(1 - r^2) ln)

        The logarithm is the homogeneous cooling state: from Haff's law (Luding 2002, Eq. (3)) the
        per-particle collision rate is t_E(0)^-1 / (1 + tau) and dtau/dt = (1 - r^2) / (4 t_E(0)).
        The linear term is empirical, for the cluster regime, where collisions go on at a rate that
        hardly falls (dense clusters): fitted to the collisions of our N = 1e4 and N = 99856 campaigns
        (nu = 0.25, r = 0.6-0.9, tc = 1e-5 s, tau <= 4000; jobs/demo.toml, jobs/luding2002.toml), it is
        within a factor 0.45-1.4 of the measured cost there, where the logarithm alone is low by up
        to 125x (r = 0.6, tau = 4000) and put the longest runs last. Boxes too small for clusters to
        grow (N <~ 2000) cost less than this.

        Its accuracy in the cluster regime (benchmarks/bench_progress.py; tau >= 10, jobs/demo.toml
        sampling, equilibrate 100): the measured cost at tau = 1000 is 0.54-0.96 of it for the six
        N = 1e4 runs of jobs/demo.toml (r = 0.6 seeds 0.54, 0.70, 0.96; r = 0.9 0.70, 0.76, 0.91) and
        1.35 for N = 4e4, r = 0.6: seed scatter and a box-size trend that no function of tau alone
        removes (a power law a (1 - r^2) tau^q fitted to the same runs, q = 1.28, gave 0.67-1.67). The
        in-run fraction ``expected_cost(tau) / expected_cost()`` is 0.64-1.42 of the true fraction of
        collisions at N = 1e4 and 1.13-1.99 at N = 4e4 (late collisions grow faster than linearly in
        tau there), so a single run's ETA can be off by 2x either way until its last quarter; a
        campaign's ETA, over many runs, averages the seed scatter out.
        """
        n = float(self.params["n_particles"])
        r = float(self.params["restitution"])
        tau = self.sampling.tau_max if tau is None else max(float(tau), 0.0)
        one_minus_r2 = max(1.0 - r * r, 1e-12)
        # 4 = 2 D: dtau/dt = (1 - r^2) / (2 D t_E(0)) (solver.Scene.tau_of), so 6 for spheres
        two_d = 6.0 if int(self.params.get("dimension", 2)) == 3 else 4.0
        cooling = two_d / one_minus_r2 * math.log1p(tau) + 2.0 * one_minus_r2 * tau
        return n * (self.equilibrate + cooling)

    def scene_error(self) -> str | None:
        """The Scene's validation message if this run's parameters are impossible, else None."""
        try:
            self.scene()
        except (ValueError, TypeError) as exc:
            return str(exc)
        return None


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign spec."""

    path: str
    text: str
    name: str
    description: str
    runs: tuple[RunSpec, ...]
    sampling: Sampling
    probes: tuple[str, ...]
    probe_options: Mapping[str, Any]
    stop: Stop
    checkpoint_interval: float
    duplicates: int = 0  # runs listed twice (same run id), dropped

    @classmethod
    def from_toml(cls, text: str, path: str = "<string>") -> CampaignSpec:
        """Parse campaign spec *text* (TOML); *path* names it in error messages (:func:`parse_spec`)."""
        return parse_spec(text, path)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], path: str = "<dict>") -> CampaignSpec:
        """The spec of a dict with the layout of the TOML file (tables as dicts, ``[[runs]]`` as a list
        of dicts), e.g. ``{"scene": {"n_particles": 500}, "grid": {"restitution": [0.9, 0.6]},
        "sampling": {"tau_min": 0.1, "tau_max": 50, "samples": 20}}``.

        The dict is written as TOML (:func:`to_toml`; numpy scalars and arrays are taken as numbers and
        lists) and parsed like a file, so it is checked the same way and :attr:`text` (copied to
        ``DIR/campaign.toml``) is a spec file that gives the same campaign. A value TOML cannot hold
        (``None``, an object) raises :class:`SpecError` naming its key.
        """
        return parse_spec(to_toml(data, path), path)

    @property
    def invalid(self) -> list[tuple[RunSpec, str]]:
        """Runs whose Scene parameters are impossible, with the Scene's message (they will fail)."""
        out = []
        for run in self.runs:
            msg = run.scene_error()
            if msg is not None:
                out.append((run, msg))
        return out


# ---- specs given as Python objects -------------------------------------------------------------
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: Any, where: str) -> str:
    if not isinstance(k, str):
        raise SpecError(f"{where.rstrip(':')}: keys must be strings, got {k!r}")
    return k if _BARE_KEY.match(k) else _toml_string(k)


def _toml_string(s: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's; DEL must be escaped too)."""
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _join(where: str, key: Any) -> str:
    """``"<dict>: scene"``, ``"<dict>: scene.n_particles"``: where a value is, for messages."""
    return f"{where} {key}" if where.endswith(":") else f"{where}.{key}"


def _plain(v: Any, where: str) -> Any:
    """*v* with numpy scalars/arrays and tuples as Python numbers and lists; SpecError if TOML has no
    form for it."""
    if isinstance(v, np.ndarray):
        v = v.tolist()
    elif isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, (bool, int, float, str)):
        return v
    if isinstance(v, Mapping):
        return {k: _plain(x, _join(where, k)) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x, f"{where}[{i}]") for i, x in enumerate(v)]
    if v is None:
        raise SpecError(f"{where}: None has no TOML form; leave the key out to get its default")
    raise SpecError(f"{where}: a {type(v).__name__} has no TOML form (numbers, strings, lists, dicts)")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k, '')} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _inline(v: Any, prefix: list[str]) -> bool:
    """Written as a value: anything but a table or an array of tables; and, inside a table, a table of
    plain values (``seed = { start = 0, count = 3 }``)."""
    if _is_table_array(v):
        return False
    if isinstance(v, dict):
        return (
            bool(prefix) and bool(v) and all(_inline(x, [""]) and not isinstance(x, dict) for x in v.values())
        )
    return True


def _emit_table(table: dict, prefix: list[str], lines: list[str]) -> None:
    plain = [(k, v) for k, v in table.items() if _inline(v, prefix)]
    tables = [(k, v) for k, v in table.items() if isinstance(v, dict) and not _inline(v, prefix)]
    arrays = [(k, v) for k, v in table.items() if _is_table_array(v)]
    if prefix and (plain or not (tables or arrays)):
        lines += ["", f"[{'.'.join(prefix)}]"]
    lines += [f"{_toml_key(k, '')} = {_toml_value(v)}" for k, v in plain]
    for k, v in tables:
        _emit_table(v, [*prefix, _toml_key(k, "")], lines)
    for k, items in arrays:
        name = [*prefix, _toml_key(k, "")]
        for item in items:
            lines += ["", f"[[{'.'.join(name)}]]"]
            inner: list[str] = []
            _emit_table(item, name, inner)
            # the element's own keys follow its [[...]] header (no [...] header of their own)
            if inner[:2] == ["", f"[{'.'.join(name)}]"]:
                inner = inner[2:]
            lines += inner


def to_toml(data: Mapping[str, Any], path: str = "<dict>") -> str:
    """A campaign spec dict as TOML text (the inverse of ``tomllib.loads``); SpecError names a key
    whose value TOML cannot hold."""
    if not isinstance(data, Mapping):
        raise SpecError(f"{path}: a campaign spec dict must be a mapping, got {type(data).__name__}")
    doc = _plain(dict(data), path + ":")
    _check_keys(doc, path)
    lines = ["# campaign spec written by coolgas (study.spec.CampaignSpec.from_dict)"]
    _emit_table(doc, [], lines)
    return "\n".join(lines) + "\n"


def _check_keys(v: Any, where: str) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _toml_key(k, where)
            _check_keys(x, _join(where, k))
    elif isinstance(v, list):
        for i, x in enumerate(v):
            _check_keys(x, f"{where}[{i}]")


def as_spec(source: CampaignSpec | Mapping[str, Any] | str | Path) -> CampaignSpec:
    """A :class:`CampaignSpec` from a spec, a dict (:meth:`CampaignSpec.from_dict`), a path, or TOML
    text (a string that is not the name of a file and holds a newline, ``=`` or ``[``)."""
    if isinstance(source, CampaignSpec):
        return source
    if isinstance(source, Mapping):
        return CampaignSpec.from_dict(source)
    if isinstance(source, Path):
        return load_spec(source)
    if isinstance(source, str):
        if "\n" in source:  # no file name holds a newline
            return parse_spec(source)
        looks_like_text = "=" in source or source.lstrip().startswith("[")
        try:
            is_file = Path(source).is_file()
        except OSError:  # e.g. a name too long to be a file's
            is_file = False
        if looks_like_text and not is_file:
            return parse_spec(source)
        return load_spec(source)
    raise TypeError(
        f"a campaign spec is a path, TOML text, a dict or a CampaignSpec; got {type(source).__name__}"
    )


# ---- parsing ------------------------------------------------------------------------------------
def load_spec(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign spec TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpecError(f"{p}: cannot read campaign spec: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SpecError(f"{p}: not a UTF-8 text file (TOML must be UTF-8): {exc}") from None
    return parse_spec(text, str(p))


def parse_spec(text: str, path: str = "<string>", *, check_probes: bool = True) -> CampaignSpec:
    """Parse campaign spec *text* (TOML); *path* is used in error messages.

    With *check_probes*, probe names and options are validated by building the probes of the first
    run with :func:`solver.probes.make_probes`.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    _unknown(doc, _TOP_KEYS, path, "")

    campaign = _table(doc, "campaign", path)
    _unknown(campaign, {"name", "description"}, path, "campaign.")
    name = _string(campaign, "name", path, "campaign.", default=Path(path).stem)
    description = _string(campaign, "description", path, "campaign.", default="")

    defaults = _table(doc, "scene", path)
    _unknown(defaults, set(RUN_PARAMETERS), path, "scene.")
    base = {**_SCENE_DEFAULTS, "equilibrate": DEFAULT_EQUILIBRATE}
    for k, v in defaults.items():
        base[k] = _param(k, v, path, f"scene.{k}")

    sampling = _sampling(_table(doc, "sampling", path, required=True), path)
    probes, probe_options = _probes(_table(doc, "probes", path), path)
    stop = _stop(_table(doc, "stop", path), path)
    ckpt = _table(doc, "checkpoint", path)
    _unknown(ckpt, {"interval"}, path, "checkpoint.")
    # [analysis]: options of `study analyze` / `study report` (they read DIR/campaign.toml); checked
    # here so that a typo fails before the campaign runs, not after
    try:
        validate_analysis_options(_table(doc, "analysis", path), source=path)
    except ValueError as exc:
        raise SpecError(str(exc)) from None
    interval = _number(ckpt, "interval", path, "checkpoint.", default=600.0, minimum=0.0)

    entries: list[tuple[str, dict]] = []
    grid = _table(doc, "grid", path)
    _unknown(grid, set(RUN_PARAMETERS), path, "grid.")
    axes = {k: _axis(k, v, path) for k, v in grid.items()}
    if axes:
        keys = list(axes)
        for i, combo in enumerate(itertools.product(*(axes[k] for k in keys))):
            entries.append((f"grid[{i}]", dict(zip(keys, combo))))
    explicit = doc.get("runs", [])
    if not isinstance(explicit, list) or not all(isinstance(e, dict) for e in explicit):
        raise SpecError(f"{_where(path, 'runs')}: must be an array of tables ([[runs]])")
    for i, entry in enumerate(explicit):
        _unknown(entry, set(RUN_PARAMETERS), path, f"runs[{i}].")
        entries.append((f"runs[{i}]", {k: _param(k, v, path, f"runs[{i}].{k}") for k, v in entry.items()}))
    if not entries:
        entries.append(("scene", {}))

    runs: list[RunSpec] = []
    seen: set[str] = set()
    duplicates = 0
    for label, overrides in entries:
        params = {**base, **overrides}
        if "n_particles" not in params:
            raise SpecError(f"{_where(path, 'scene.n_particles')}: required (in [scene], [grid] or [[runs]])")
        key = _key_of(label, overrides)
        if params["restitution"] == 1.0:
            raise SpecError(
                f"{_where(path, key('restitution'))}: restitution = 1 (elastic) has no reduced "
                "time "
                "tau = (1 - r^2) t / (4 t_E(0)); a campaign samples on a tau grid, so use r < 1"
            )
        run = RunSpec(
            label=label,
            params=params,
            sampling=sampling,
            probes=probes,
            probe_options=probe_options,
            stop=stop,
            checkpoint_interval=interval,
        )
        if run.run_id in seen:
            duplicates += 1
            continue
        seen.add(run.run_id)
        runs.append(run)

    spec = CampaignSpec(
        path=path,
        text=text,
        name=name,
        description=description,
        runs=tuple(runs),
        sampling=sampling,
        probes=probes,
        probe_options=probe_options,
        stop=stop,
        checkpoint_interval=interval,
        duplicates=duplicates,
    )
    if check_probes and probes:
        _check_probes(spec, path)
    return spec


def _key_of(label: str, overrides: Mapping[str, Any]):
    def key(name: str) -> str:
        if name not in overrides:
            return f"scene.{name}"
        return f"grid.{name}" if label.startswith("grid") else f"{label}.{name}"

    return key


def _unknown(table: Mapping, known: set, path: str, prefix: str) -> None:
    bad = sorted(set(table) - known)
    if bad:
        raise SpecError(
            f"{_where(path, prefix + bad[0])}: unknown key"
            + (f" (also: {', '.join(bad[1:])})" if len(bad) > 1 else "")
            + f"; allowed in [{prefix.rstrip('.') or 'top level'}]: {', '.join(sorted(known))}"
        )


def _table(doc: Mapping, key: str, path: str, required: bool = False) -> dict:
    if key not in doc:
        if required:
            raise SpecError(f"{_where(path, key)}: required table [{key}] is missing")
        return {}
    v = doc[key]
    if not isinstance(v, dict):
        raise SpecError(f"{_where(path, key)}: must be a table ([{key}])")
    return v


def _string(table: Mapping, key: str, path: str, prefix: str, default: str) -> str:
    v = table.get(key, default)
    if not isinstance(v, str):
        raise SpecError(f"{_where(path, prefix + key)}: must be a string, got {v!r}")
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(
    table: Mapping,
    key: str,
    path: str,
    prefix: str,
    *,
    default: Any = None,
    minimum: float | None = None,
    positive: bool = False,
    integer: bool = False,
):
    if key not in table:
        return default
    v = table[key]
    where = _where(path, prefix + key)
    if not _is_number(v) or not math.isfinite(v):
        raise SpecError(f"{where}: must be a finite number, got {v!r}")
    if integer:
        if float(v) != int(v):
            raise SpecError(f"{where}: must be an integer, got {v!r}")
        v = int(v)
    else:
        v = float(v)
    if positive and not v > 0:
        raise SpecError(f"{where}: must be > 0, got {v!r}")
    if minimum is not None and v < minimum:
        raise SpecError(f"{where}: must be >= {minimum}, got {v!r}")
    return v


def _param(name: str, v: Any, path: str, where_key: str) -> Any:
    """Type-check one run parameter (ranges are the Scene's job, at run time)."""
    where = _where(path, where_key)
    if name in _ARRAY_PARAMETERS:
        if not isinstance(v, list) or not all(_is_number(x) for x in v):
            raise SpecError(f"{where}: must be a list of numbers (one per particle), got {v!r}")
        return tuple(float(x) for x in v)
    if not _is_number(v) or not math.isfinite(v):
        raise SpecError(f"{where}: must be a finite number, got {v!r}")
    if name in _INT_PARAMETERS:
        if float(v) != int(v):
            raise SpecError(f"{where}: must be an integer, got {v!r}")
        return int(v)
    if name == "equilibrate" and v < 0:
        raise SpecError(f"{where}: must be >= 0 collisions per particle, got {v!r}")
    return float(v)


def _axis(name: str, v: Any, path: str) -> list:
    where_key = f"grid.{name}"
    if isinstance(v, dict):
        if name not in _INT_PARAMETERS:
            raise SpecError(
                f"{_where(path, where_key)}: {{start, count}} ranges are for integers "
                "(n_particles, seed, dimension); give a list"
            )
        _unknown(v, {"start", "count", "step"}, path, where_key + ".")
        start = _number(v, "start", path, where_key + ".", default=0, integer=True, minimum=0)
        count = _number(v, "count", path, where_key + ".", integer=True, positive=True)
        if count is None:
            raise SpecError(f"{_where(path, where_key + '.count')}: required")
        step = _number(v, "step", path, where_key + ".", default=1, integer=True, positive=True)
        return [start + i * step for i in range(count)]
    if not isinstance(v, list) or not v:
        raise SpecError(f"{_where(path, where_key)}: must be a non-empty list of values, got {v!r}")
    return [_param(name, x, path, f"{where_key}[{i}]") for i, x in enumerate(v)]


def _sampling(t: Mapping, path: str) -> Sampling:
    _unknown(t, {"tau_min", "tau_max", "samples"}, path, "sampling.")
    for k in ("tau_min", "tau_max", "samples"):
        if k not in t:
            raise SpecError(f"{_where(path, 'sampling.' + k)}: required")
    tau_min = _number(t, "tau_min", path, "sampling.", positive=True)
    tau_max = _number(t, "tau_max", path, "sampling.", positive=True)
    samples = _number(t, "samples", path, "sampling.", integer=True, minimum=2)
    if not tau_max > tau_min:
        raise SpecError(f"{_where(path, 'sampling.tau_max')}: must be > tau_min = {tau_min}, got {tau_max}")
    return Sampling(tau_min, tau_max, samples)


def _probes(t: Mapping, path: str) -> tuple[tuple[str, ...], dict]:
    """Probe names and their options, resolved against the probes' defaults (so a change of a
    default changes the run id)."""
    names = t.get("names", [])
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SpecError(f"{_where(path, 'probes.names')}: must be a list of probe names, got {names!r}")
    if len(set(names)) != len(names):
        raise SpecError(f"{_where(path, 'probes.names')}: a probe is listed twice: {names!r}")
    given = {}
    for k, v in t.items():
        if k == "names":
            continue
        if not isinstance(v, dict):
            raise SpecError(
                f"{_where(path, 'probes.' + k)}: unknown key (probe options go in a "
                f"sub-table [probes.{k}] of a probe listed in names)"
            )
        if k not in names:
            raise SpecError(
                f"{_where(path, 'probes.' + k)}: options for probe {k!r}, which is not "
                f"in probes.names = {names!r}"
            )
        given[k] = dict(v)
    try:
        from solver.probes import PROBE_NAMES, resolve_options
    except ImportError as exc:  # pragma: no cover
        raise SpecError(f"{_where(path, 'probes')}: solver.probes is not available ({exc})") from None
    for n in names:
        if n not in PROBE_NAMES:
            raise SpecError(
                f"{_where(path, 'probes.names')}: unknown probe {n!r}; known: {', '.join(PROBE_NAMES)}"
            )
    try:
        resolved = resolve_options(names, given)
    except ValueError as exc:
        raise SpecError(f"{_where(path, 'probes')}: {exc}") from None
    options = {}
    for k, v in resolved.items():
        try:
            canonical(v)
        except (TypeError, ValueError) as exc:
            raise SpecError(f"{_where(path, 'probes.' + k)}: {exc}") from None
        options[k] = {o: list(x) if isinstance(x, tuple) else x for o, x in v.items()}
    return tuple(names), options


def _stop(t: Mapping, path: str) -> Stop:
    _unknown(t, {"wall_time", "collisions"}, path, "stop.")
    return Stop(
        wall_time=_number(t, "wall_time", path, "stop.", positive=True),
        collisions=_number(t, "collisions", path, "stop.", integer=True, positive=True),
    )


def _check_probes(spec: CampaignSpec, path: str) -> None:
    """Build the probes once per distinct geometry: catches options impossible for some scene
    (e.g. an rdf range beyond half the box) before anything runs."""
    from solver.probes import make_probes

    seen = set()
    for run in spec.runs:
        p = run.params
        geometry = (p["n_particles"], p["packing_fraction"], p["diameter"], p["diameters"])
        if geometry in seen:
            continue
        seen.add(geometry)
        try:
            scene = run.scene()
        except (ValueError, TypeError):
            continue  # that run fails on its own at run time
        try:
            make_probes(spec.probes, scene, spec.probe_options)
        except (ValueError, TypeError) as exc:
            raise SpecError(f"{_where(path, 'probes')}: {run.label}: {exc}") from None
        except MemoryError:
            raise SpecError(
                f"{path}: {run.label}: n_particles = {scene.n_particles} is too large: the "
                f"arrays of the probes {', '.join(spec.probes)} do not fit in memory"
            ) from None


def runs_by_cost(runs: Sequence[RunSpec]) -> list[RunSpec]:
    """Runs sorted longest expected first (ties broken by run id, so the order is reproducible)."""
    return sorted(runs, key=lambda r: (-r.expected_cost(), r.run_id))


#: Keys of a campaign's optional ``[analysis]`` table (in the spec, copied to DIR/campaign.toml).
ANALYSIS_KEYS = {
    "haff_threshold": "relative deviation from Haff's law that counts as departure (default 0.05)",
    "strong_threshold": "a second, larger threshold reported beside it (default 0.5: 'substantial')",
    "decay_window": "[tau_min, tau_max] of the energy-decay fit (default: the rule of DecayExponent)",
    "slope_width_decades": "full width of the local-slope smoothing window in decades of tau (default 0.5)",
    "plateau_k": "plateau tolerance of alpha(tau) in pooled seed errors (default 3)",
    "window_edges": "tau edges of the window map, increasing, > 0 (default: 1, 2, 4, 10, ... to the end)",
}


def validate_analysis_options(table: dict, source: str = "[analysis]") -> dict:
    """Check an ``[analysis]`` table; errors name the key and the file."""
    if not isinstance(table, dict):
        raise ValueError(f"{source}: [analysis] must be a table")
    unknown = sorted(set(table) - set(ANALYSIS_KEYS))
    if unknown:
        raise ValueError(
            f"{source}: unknown key(s) in [analysis]: {', '.join(unknown)}; "
            f"known: {', '.join(sorted(ANALYSIS_KEYS))}"
        )
    out = {}
    for key in ("haff_threshold", "strong_threshold"):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0):
                raise ValueError(f"{source}: [analysis] {key} = {v!r} is invalid: allowed a number > 0")
            out[key] = float(v)
    for key in ("slope_width_decades", "plateau_k"):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(
                    f"{source}: [analysis] {key} = {v!r} is invalid: allowed a finite number > 0"
                )
            out[key] = float(v)
    if "decay_window" in table:
        w = table["decay_window"]
        ok = (
            isinstance(w, (list, tuple))
            and len(w) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)
            and 0 < w[0] < w[1]
        )
        if not ok:
            raise ValueError(
                f"{source}: [analysis] decay_window = {w!r} is invalid: allowed "
                "[tau_min, tau_max] with 0 < tau_min < tau_max"
            )
        out["decay_window"] = (float(w[0]), float(w[1]))
    if "window_edges" in table:
        e = table["window_edges"]
        numbers = isinstance(e, (list, tuple)) and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in e
        )
        if not (numbers and len(e) >= 2 and e[0] > 0 and all(a < b for a, b in zip(e, e[1:]))):
            raise ValueError(
                f"{source}: [analysis] window_edges = {e!r} is invalid: allowed a list of at least 2 "
                "tau values, > 0 and strictly increasing, e.g. [10, 40, 100, 400, 1000]"
            )
        out["window_edges"] = tuple(float(x) for x in e)
    return out
