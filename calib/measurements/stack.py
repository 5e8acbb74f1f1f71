"""Several measurement sets in one calibration: one rig per set, one vector of robot errors.

A setup may name several measurement sets (``[measurement.NAME]``, :func:`calib.model.setup_file.measurement_sets`),
each of its own kind. Each set gets its own :class:`~calib.model.rig.Rig` (the same robot and selection preset,
its chain ending at its own link), so two sets may select different parameters: a set whose chain ends at
another link has another last origin. The calibration estimates ONE vector ``dk`` over the union of the
sets' parameter names (:class:`RigStack`), and each set's rig selects every name of the union on its chain
(the paper rule's module errors of one set's last origin move another set's link below it too); each set's
nuisance parameters stay its own, named ``<set>.<name>``.

:class:`StackedObservation` satisfies the :class:`~calib.measurements.kinds.base.Observation` protocol over
``x = [dk; nu_1; nu_2; ...]``: each set's residual and Jacobian columns are scattered into it by name, and
each block is whitened by its set's σ, so that the stacked rows are in units of their noise (σ = 1). The
estimators, the gauge (:mod:`calib.analysis.gauge`) and :class:`~calib.estimators.problem.Problem` see one
observation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from calib.errors import SetupError
from calib.measurements.kinds import observe as observe_kind
from calib.measurements.kinds.base import Nuisance, noise_residual_of, residual_of, scaled_normal_equations
from calib.model.chain import Origin
from calib.model.parameters import ParameterSet, from_names
from calib.model.rig import Rig, build_rig
from calib.model.setup_file import Setup
from calib.model.urdf import Robot


@dataclass(frozen=True, eq=False)
class RigStack:
    """The rigs of several measurement sets and the union of their selected errors.

    It stands where one :class:`~calib.model.rig.Rig` stands for :class:`~calib.estimators.problem.Problem`,
    :class:`~calib.model.prior.Prior` and :func:`calib.analysis.gauge.select_base`: ``parameters`` is the
    layout of ``dk``, ``with_parameters`` selects in every set at once.

    Attributes:
        setup: The whole setup (every set).
        rigs: ``{set name: Rig}`` in the setup's order, each with the part of ``parameters`` on its chain.
        parameters: The union of the sets' selections: the layout of ``dk``. Origins are numbered over
            :attr:`origins`.
        origins: The union of the sets' origins, in order of first appearance (root first).
        preset: The setup's preset after defaults (the same for every set).
    """

    setup: Setup
    rigs: dict[str, Rig]
    parameters: ParameterSet
    origins: tuple[Origin, ...]
    preset: str

    @classmethod
    def of(cls, rig: Rig) -> "RigStack":
        """The stack of one rig: its one set, named after its measurement table (a single ``[measurement]``: its
        kind), with the rig's own selection."""
        return cls(rig.setup, {rig.setup.measurement.set_name: rig}, rig.parameters, tuple(rig.origins), rig.preset)

    @property
    def names(self) -> tuple[str, ...]:
        """The set names, in the setup's order."""
        return tuple(self.rigs)

    @property
    def kinds(self) -> dict[str, str]:
        """``{set name: kind}``."""
        return {name: rig.kind for name, rig in self.rigs.items()}

    @property
    def robot(self) -> Robot:
        return next(iter(self.rigs.values())).robot

    @cached_property
    def _labels(self) -> tuple[str, ...]:
        """Each origin's label in the first set that has it; a label an earlier origin holds already (two chains'
        last origins, each its set's ``LM``) is the origin's joint name instead."""
        labels: dict[str, str] = {}
        for rig in self.rigs.values():
            for origin, label in zip(rig.origins, rig._labels):
                if origin.joint not in labels:
                    labels[origin.joint] = origin.joint if label in labels.values() else label
        return tuple(labels[o.joint] for o in self.origins)

    def columns(self, name: str) -> np.ndarray:
        """(p_set,) the index in ``dk`` of each selected parameter of set ``name``, in the set rig's order."""
        return np.array([self.parameters.index(n) for n in self.rigs[name].parameters.names], dtype=int)

    def split(self, dk: np.ndarray) -> dict[str, np.ndarray]:
        """``{set name: its rig's dk}`` of a union ``dk`` (p,)."""
        dk = np.asarray(dk, dtype=float)
        return {name: dk[self.columns(name)] for name in self.rigs}

    def parameter_set(self, preset: str, names: tuple[str, ...] = (), error_model: str | None = None
                      ) -> ParameterSet:
        """A selection over the union: ``"custom"`` with ``names`` (any order), else the union of every set's
        ``preset`` selection, in the order of :attr:`origins`."""
        model = error_model or self.parameters.error_model
        if preset != "custom":
            wanted = set()
            for rig in self.rigs.values():
                wanted |= set(rig.parameter_set(preset, error_model=model).names)
            names = tuple(n for n in _union_order(self.origins) if n in wanted)
        return from_names(names, [o.joint for o in self.origins], self._labels, model)

    @cached_property
    def _candidates(self) -> dict[str, frozenset[str]]:
        """``{set name: the names of every candidate on its chain}`` (its rig's ``"full"`` selection)."""
        return {name: frozenset(rig.parameter_set("full").names) for name, rig in self.rigs.items()}

    def with_parameters(self, parameters: ParameterSet, selecting: bool = False) -> "RigStack":
        """The stack with another union selection; each set's rig keeps the names on its chain. ``selecting``: a
        selection among this stack's, each set's rig by :meth:`~calib.model.rig.Rig.selecting` (its model made
        from the set's own)."""
        rigs = {}
        for name, rig in self.rigs.items():
            own = self._candidates[name]
            chosen = tuple(n for n in parameters.names if n in own)
            chosen = rig.parameter_set("custom", chosen, error_model=parameters.error_model)
            rigs[name] = rig.selecting(chosen) if selecting else rig.with_parameters(chosen)
        out = RigStack(self.setup, rigs, parameters, self.origins, self.preset)
        out.__dict__["_candidates"] = self._candidates  # the same chains: the same candidates and labels
        out.__dict__["_labels"] = self._labels
        return out

    def subset(self, names: tuple[str, ...]) -> "RigStack":
        """The stack of the sets ``names`` alone: a stack of its own, as :func:`build_stack` makes it of those
        sets: its origins the union of theirs (an origin on another set's chain only is not one of them), its
        labels theirs, its selection the part of :attr:`parameters` on their chains (in this stack's order)."""
        rigs = {name: self.rigs[name] for name in names}
        origins = _union_origins(rigs)
        own = set().union(*(rig.parameters.names for rig in rigs.values()))
        chosen = tuple(n for n in self.parameters.names if n in own)
        return _stack(self.setup, rigs, origins, chosen, self.parameters.error_model, self.preset)

    def observe(self, data: "SetsData", sigmas: dict[str, float] | None = None,
                reference: float | None = None) -> "StackedObservation":
        """The stacked observation of ``data`` (one data set per set), its rows in units of ``reference`` [m]
        (None: whitened)."""
        return StackedObservation(self, data, sigmas, reference=reference)


def _union_origins(rigs: dict[str, Rig]) -> tuple[Origin, ...]:
    """The union of the rigs' origins, in order of first appearance (the first rig's chain first)."""
    origins: dict[str, Origin] = {}
    for rig in rigs.values():
        for origin in rig.origins:
            origins.setdefault(origin.joint, origin)
    return tuple(origins.values())


def _stack(setup: Setup, rigs: dict[str, Rig], origins: tuple[Origin, ...], names: tuple[str, ...],
           error_model: str, preset: str) -> RigStack:
    """The stack of ``rigs`` over ``origins`` (their union) selecting ``names`` (in that order)."""
    empty = RigStack(setup, rigs, ParameterSet((), len(origins), error_model), origins, preset)
    return RigStack(setup, rigs, empty.parameter_set("custom", names), origins, preset)


def _union_order(origins: tuple[Origin, ...]) -> tuple[str, ...]:
    from calib.model.transforms import ORIGIN_KINDS

    return tuple(f"{o.joint}.{k}" for o in origins for k in ORIGIN_KINDS)


def check_set_options(rig: Rig) -> None:
    """Check a named set's kind keys now (the kind's ``options``), before anything is computed; a kind's errors
    name the set's own table (``measurement.NAME.KEY``).

    Raises:
        SetupError: the kind refuses one of the set's keys.
    """
    from calib.measurements.kinds import kind_of

    check = getattr(kind_of(rig), "options", None)
    if check is not None:
        check(rig)


def build_stack(robot: Robot, setup: Setup) -> RigStack:
    """One rig per measurement set of ``setup`` (:func:`calib.model.rig.build_rig`), and the union of their
    selections.

    Raises:
        SetupError: two sets' chains hold origins of the same name that are not the same origin (an
            appended ``tool`` origin after different joints), or the sets' error models differ.
        InputError: (a subclass) from :func:`~calib.model.rig.build_rig` for any set.
    """
    rigs = {name: build_rig(robot, setup.for_set(name)) for name in setup.set_names}
    for rig in rigs.values():
        check_set_options(rig)
    seen_before: dict[str, tuple[Origin, str | None]] = {}
    for name, rig in rigs.items():
        before = None
        for origin in rig.origins:
            seen = seen_before.setdefault(origin.joint, (origin, before))
            if seen[1] != before or not np.allclose(seen[0].nominal, origin.nominal):
                raise SetupError(f"the chain of set '{name}' has an origin '{origin.joint}' that is not the other "
                                 "sets' origin of that name.", path=setup.path, key=rig.setup.measurement.link_key,
                                 hint="Fix each set's measured link to a link whose own joint is fixed, or to the "
                                      "same link as the other sets.")
            before = origin.joint
    models = {rig.parameters.error_model for rig in rigs.values()}
    if len(models) > 1:
        raise SetupError(f"the measurement sets select parameters in different error models ({', '.join(models)}).",
                         path=setup.path, key="parameters.error_model", hint="Give parameters.error_model.")
    model = models.pop()
    union = _union_origins(rigs)
    selected = set().union(*(rig.parameters.names for rig in rigs.values()))
    names = tuple(n for n in _union_order(union) if n in selected)
    for name, rig in rigs.items():  # each set's rig: every union parameter on its chain (one robot, one dk)
        on_chain = set(rig.parameter_set("full").names)
        chosen = tuple(n for n in names if n in on_chain)
        if set(chosen) != set(rig.parameters.names):
            rigs[name] = rig.with_parameters(rig.parameter_set("custom", chosen, error_model=model))
    return _stack(setup, rigs, union, names, model, next(iter(rigs.values())).preset)


@dataclass(frozen=True)
class SetsData:
    """One data set per measurement set.

    Attributes:
        sets: ``{set name: data set of that set's kind}``, in the setup's order.
    """

    sets: dict[str, object]

    def __len__(self) -> int:
        """Poses over every set."""
        return sum(len(data) for data in self.sets.values())


class StackedObservation:
    """The observations of several sets as one, over ``x = [dk; nu_1; nu_2; ...]``.

    Rows are each set's residual rows in the setup's order, multiplied by ``sigma / σ_s`` (``σ_s`` that set's σ):
    each row's noise is then ``sigma``, the reference. The default reference is 1 (whitened rows); a fit takes its
    first set's σ, so that a stack of one set has the set's own rows, in metres, bit for bit. The robot columns
    of each set are scattered into ``dk`` by name, its nuisance columns are its own block (named ``<set>.<name>``
    when there are several sets, the set's own names for one).

    Args:
        stack: The rigs and the union selection.
        data: One data set per set.
        sigmas: ``{set name: σ per residual coordinate}`` [m] weighing each block; None = each set's setup σ.
        observations: The sets' observations when already built (they keep their caches).
        reference: The noise σ of the weighted rows [m]; None = 1 (whitened).
    """

    def __init__(self, stack: RigStack, data: SetsData, sigmas: dict[str, float] | None = None,
                 observations: dict | None = None, reference: float | None = None) -> None:
        if tuple(data.sets) != stack.names:
            raise ValueError(f"data sets {tuple(data.sets)} do not match the setup's sets {stack.names}")
        self.rig, self.data = stack, data
        self.observations = observations or {name: observe_kind(rig, data.sets[name]) for name, rig in stack.rigs.items()}
        self.sigmas = {name: float(o.sigma) for name, o in self.observations.items()} if sigmas is None else \
            {name: float(sigmas[name]) for name in stack.names}
        self.sigma = 1.0 if reference is None else float(reference)
        self.weights = {name: self.sigma / s for name, s in self.sigmas.items()}
        """``{set name: sigma / σ_s}``: the factor of each set's rows (exactly 1 for a set whose σ is the reference)."""
        self.columns = {name: stack.columns(name) for name in stack.names}
        rows, slices, names, units, initial, groups = 0, {}, [], [], [], {}
        self.rows: dict[str, slice] = {}
        for name, o in self.observations.items():
            prefix = f"{name}." if len(self.observations) > 1 else ""
            self.rows[name] = slice(rows, rows + o.n_data)
            rows += o.n_data
            k0 = len(names)
            slices[name] = slice(k0, k0 + len(o.nuisance))
            names += [f"{prefix}{n}" for n in o.nuisance.names]
            units += list(o.nuisance.units)
            initial.append(np.asarray(o.nuisance.initial, dtype=float))
            groups.update({f"{prefix}{g}": (k0 + a, k0 + b) for g, (a, b) in o.nuisance.groups.items()})
        self.nuisance_slices = slices
        self.nuisance = Nuisance(tuple(names), tuple(units), np.concatenate(initial) if initial else np.zeros(0),
                                 groups)
        self.n_data = rows
        only = next(iter(self.observations)) if len(self.observations) == 1 else None
        self._own = only is not None and self.weights[only] == 1.0 and \
            np.array_equal(self.columns[only], np.arange(len(stack.parameters)))
        """One set in its own units and layout: its rows and columns are the stack's, passed on as they are."""

    def with_sigmas(self, sigmas: dict[str, float], reference: float | None = None) -> "StackedObservation":
        """The same observation (the sets' observations and caches) weighed with other σ [m], its rows in units of
        ``reference`` [m] (None: the same reference as this one)."""
        return StackedObservation(self.rig, self.data, sigmas, self.observations,
                                  self.sigma if reference is None else reference)

    def split(self, dk: np.ndarray, nu: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{set name: (its dk, its nu)}`` of the stacked unknowns."""
        dk, nu = np.asarray(dk, dtype=float), np.asarray(nu, dtype=float)
        return {name: (dk[self.columns[name]], nu[self.nuisance_slices[name]]) for name in self.rig.names}

    def evaluate(self, dk: np.ndarray, nu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted ``e`` (n_data,) and ``J`` (n_data, p + k) at ``(dk, nu)``."""
        if self._own:
            return next(iter(self.observations.values())).evaluate(dk, nu)
        p = len(dk)
        e = np.zeros(self.n_data)
        J = np.zeros((self.n_data, p + len(self.nuisance)))
        for name, (dk_s, nu_s) in self.split(dk, nu).items():
            e_s, J_s = self.observations[name].evaluate(dk_s, nu_s)
            w, rows, cols = self.weights[name], self.rows[name], self.columns[name]
            e[rows] = w * e_s[: rows.stop - rows.start]
            J[rows, cols] = w * J_s[: rows.stop - rows.start, : len(cols)]
            J[rows, p + self.nuisance_slices[name].start: p + self.nuisance_slices[name].stop] = \
                w * J_s[: rows.stop - rows.start, len(cols):]
        return e, J

    def set_normal_equations(self, dk: np.ndarray, nu: np.ndarray, scale: np.ndarray
                             ) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
        """``{set name: (cost, H, g)}``: each set's weighted rows' ``e·e``, ``AᵀA`` and ``Aᵀe`` of the column-scaled
        ``A = J · diag(scale)`` (p + k,), in the stacked layout (zero off the set's columns), from the set's own
        :func:`~calib.measurements.kinds.base.scaled_normal_equations` (its structure kept: sockets, ...)."""
        p, size = len(dk), len(scale)
        if self._own:
            name, o = next(iter(self.observations.items()))
            return {name: scaled_normal_equations(o, dk, nu, scale)}
        out = {}
        for name, (dk_s, nu_s) in self.split(dk, nu).items():
            k = self.nuisance_slices[name]
            idx = np.concatenate([self.columns[name], p + np.arange(k.start, k.stop)])
            cost, H_s, g_s = scaled_normal_equations(self.observations[name], dk_s, nu_s, scale[idx])
            w2 = self.weights[name] ** 2
            H, g = np.zeros((size, size)), np.zeros(size)
            H[np.ix_(idx, idx)] = w2 * H_s
            g[idx] = w2 * g_s
            out[name] = (w2 * cost, H, g)
        return out

    def scaled_normal_equations(self, dk: np.ndarray, nu: np.ndarray, scale: np.ndarray
                                ) -> tuple[float, np.ndarray, np.ndarray]:
        """The cost, ``H`` and ``g`` of every set's weighted rows (:meth:`set_normal_equations`, summed)."""
        blocks = list(self.set_normal_equations(dk, nu, scale).values())
        cost, H, g = blocks[0]
        for c, H_s, g_s in blocks[1:]:
            cost, H, g = cost + c, H + H_s, g + g_s
        return cost, H, g

    def pose_groups(self) -> list[np.ndarray]:
        """The stacked rows of each pose, set after set, then each set's rows that belong to no single pose (a
        sockets placement's distances): the updates of a one-pass filter
        (:func:`calib.estimators.online.online_ekf_rows`)."""
        poses, rest = [], []
        for name, o in self.observations.items():
            start, n = self.rows[name].start, len(self.data.sets[name])
            per_pose = o.data_residual(np.zeros(o.n_data)).size // n
            poses += [start + np.arange(i * per_pose, (i + 1) * per_pose) for i in range(n)]
            if o.n_data > n * per_pose:
                rest.append(start + np.arange(n * per_pose, o.n_data))
        return poses + rest

    def set_residuals(self, dk: np.ndarray, nu: np.ndarray) -> dict[str, np.ndarray]:
        """``{set name: its residual rows}`` in metres (not whitened) at ``(dk, nu)``."""
        out = {}
        for name, (dk_s, nu_s) in self.split(dk, nu).items():
            out[name] = residual_of(self.observations[name], dk_s, nu_s)
        return out

    def residual(self, dk: np.ndarray, nu: np.ndarray) -> np.ndarray:
        """(n_data,) weighted ``e`` alone."""
        parts = self.set_residuals(dk, nu)
        return np.concatenate([self.weights[name] * parts[name] for name in self.rig.names])

    def data_residual(self, e: np.ndarray) -> np.ndarray:
        """(n_data,) the weighted measurement rows (:meth:`set_data_residuals` gives each set's in its units)."""
        return np.asarray(e[: self.n_data])

    def set_data_residuals(self, e: np.ndarray) -> dict[str, np.ndarray]:
        """``{set name: its measurement residual in metres, in its kind's shape}`` of stacked weighted rows ``e``
        (the set's ``data_residual``: (n, L, 2) for spots; a sockets set without its distance rows)."""
        e = np.asarray(e, dtype=float)
        return {name: o.data_residual(e[self.rows[name]] / self.weights[name]) for name, o in self.observations.items()}

    def set_noise_residuals(self, e: np.ndarray) -> dict[str, np.ndarray]:
        """``{set name: its measurement rows in metres of equal noise}`` of stacked weighted rows ``e``
        (:func:`calib.measurements.kinds.base.noise_residual_of`: what each set's σ is estimated from)."""
        e = np.asarray(e, dtype=float)
        return {name: noise_residual_of(o, e[self.rows[name]] / self.weights[name])
                for name, o in self.observations.items()}

    def fit_nuisance(self, dk: np.ndarray) -> np.ndarray:
        """(k,) each set's nuisance fitted to its data for fixed robot errors ``dk`` (the sets' nuisance are
        independent)."""
        dk = np.asarray(dk, dtype=float)
        parts = [np.asarray(self.observations[name].fit_nuisance(dk[self.columns[name]]), dtype=float)
                 for name in self.rig.names]
        return np.concatenate(parts) if parts else np.zeros(0)


def stacked_urdf(stack: RigStack, dk: np.ndarray) -> str:
    """The URDF text with the errors ``dk`` (the union, p,) [m, rad] of every set's chain written in place (an
    origin shared by several sets once) and the ``tool`` frame of a chain that appends one
    (:func:`~calib.model.urdf_writer.tool_frame_links`), the rest of the file as read (:mod:`calib.model.urdf_writer`)."""
    from calib.model.urdf_text import edit_urdf
    from calib.model.urdf_writer import _source, origin_edits, tool_added_links, tool_frame_links

    edits, tools = {}, {}
    for name, rig in stack.rigs.items():
        for edit in origin_edits(rig, stack.split(dk)[name]):
            edits.setdefault(edit.joint, edit)
        for link in tool_frame_links(rig, stack.split(dk)[name]):
            tools.setdefault(link[0], link)
    return edit_urdf(_source(next(iter(stack.rigs.values()))), list(edits.values()),
                     tool_added_links(tools.values()))


def observe(rig, data):
    """The observation of ``data`` on ``rig``: stacked for several sets (:class:`SetsData` on a
    :class:`RigStack`), else the kind's (:func:`calib.measurements.kinds.observe`)."""
    if isinstance(data, SetsData):
        return rig.observe(data)
    return observe_kind(rig, data)


__all__ = ["RigStack", "SetsData", "StackedObservation", "build_stack", "observe", "stacked_urdf"]
