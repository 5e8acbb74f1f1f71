"""The rank rule's refusals, for one measurement set or several: before the fit and at the fitted robot.

:func:`refuse_undetermined` (a custom selection the data cannot determine once the nuisance is fitted),
:func:`refuse_unseen` (directions that move the tool point and that the data see too weakly, before the fit:
:func:`calib.analysis.gauge.unseen_directions` at the nominal robot) and :func:`refuse_moved_unseen` (the same at
the fitted robot, after it). Each raises :class:`~calib.errors.IdentifiabilityError` naming the directions and the
kinds' fixes (a kind's ``unseen_fix``); `calib run` runs all three, `calib analyze` reports what they would say.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from calib.analysis.gauge import GaugeSelection, UnseenDirection, unseen_directions
from calib.analysis.identifiability import UNSEEN_LENGTH, predicted_length
from calib.errors import IdentifiabilityError
from calib.measurements.kinds import kind_of
from calib.measurements.stack import RigStack, SetsData
from calib.model.rig import Rig
from calib.threads import single_threaded

log = logging.getLogger(__name__)


def _wording(rig: Rig | RigStack) -> tuple[bool, Rig | RigStack]:
    """``(several, the one set's rig or the stack)``: how the rank rules name the data."""
    if isinstance(rig, RigStack) and len(rig.rigs) == 1:
        return False, next(iter(rig.rigs.values()))
    return isinstance(rig, RigStack), rig


def refuse_undetermined(rig: Rig | RigStack, selection: GaugeSelection) -> None:
    """Raise :class:`IdentifiabilityError` when a custom selection holds directions the data cannot determine.

    A direction is undetermined once the nuisance is fitted (``selection.null``): for a marker of unknown offset,
    the last joint's rotation about its own axis; for a flush contact, a rotation the contact tilts reproduce.
    ``rig`` may be several measurement sets (a :class:`~calib.measurements.stack.RigStack`), each set's nuisance
    fitted.
    """
    if not selection.null:
        return
    several, one = _wording(rig)
    shown = "; ".join(d.describe() for d in selection.null[:6])
    more = f"; and {len(selection.null) - 6} more" if len(selection.null) > 6 else ""
    who = _who(rig)
    own = "each set's own unknowns are" if several else f"the {one.kind} kind's own unknowns are"
    raise IdentifiabilityError(
        f"{who} cannot determine {len(selection.null)} of the {len(rig.parameters)} selected parameters once "
        f"{own} fitted: {shown}{more}.", unidentifiable=tuple(d.names[0] for d in selection.null),
        path=rig.setup.path, key="parameters.estimate",
        hint=f"Remove them from parameters.estimate, {'add a set that sees them, ' if several else ''}or use "
             'preset = "full" (every candidate, the prior bounding the redundant directions).')


def refuse_unseen(rig: Rig | RigStack, data, problem=None) -> tuple[UnseenDirection, ...]:
    """Raise :class:`IdentifiabilityError` when the data see a direction that moves the tool point so weakly that
    the noise moves the fit along it; return the directions they do not see at all.

    The rank rule of :func:`calib.analysis.gauge.unseen_directions`, before any fit: the error names each weakly
    seen direction by its largest members and the fixes. A direction the data do not see at all (``std`` inf)
    gets no gradient: the prior holds it at its nominal value, so the calibrated URDF is no worse there than the
    nominal one, and no better. Those are returned (and logged as one warning line) for the report and
    ``results.json`` to name; a custom selection that the data cannot determine is refused before this, by
    :func:`refuse_undetermined`. ``rig`` and ``data`` may be several measurement sets (a
    :class:`~calib.measurements.stack.RigStack` and its :class:`~calib.measurements.stack.SetsData`); ``problem``
    is their ``Problem`` when the caller has one (its Jacobian is reused).
    """
    blind, error = _unseen(rig, data, unseen_directions(rig, data, problem=problem))
    if blind:
        log.warning("%s do not see %d direction%s of the selected parameters at all (the prior keeps %s at nominal: "
                    "the calibrated URDF is no better there than the nominal one): %s%s. To see %s: %s.", _who(rig),
                    len(blind), "s" if len(blind) > 1 else "", "them" if len(blind) > 1 else "it",
                    "; ".join(d.describe() for d in blind[:4]), f"; and {len(blind) - 4} more" if len(blind) > 4 else "",
                    "them" if len(blind) > 1 else "it", "; ".join(_unseen_fixes(rig, data, blind)))
    if error is not None:
        raise error
    return blind


def _unseen(rig: Rig | RigStack, data, every: tuple[UnseenDirection, ...]
            ) -> tuple[tuple[UnseenDirection, ...], IdentifiabilityError | None]:
    """``(blind, refusal)`` of the rank rule's directions: those not seen at all, and the error that names the
    weakly seen ones and the kinds' invariances (None when there are none)."""
    unseen = tuple(d for d in every if not math.isinf(d.std) or d.symmetry)
    blind = tuple(d for d in every if math.isinf(d.std) and not d.symmetry)
    if not unseen:
        return blind, None
    several, _ = _wording(rig)
    first = unseen[0]
    point = "the sets' tool points" if several else "the tool point"
    tracker = "trackers of each set's point on its poses give" if several else \
        "tracker of the point on the same poses gives"
    return blind, _refusal(
        rig, data, unseen,
        f"{_who(rig)} cannot see {len(unseen)} direction{'s' if len(unseen) > 1 else ''} of the {len(rig.parameters)} "
        f"selected parameters that move{'s' if len(unseen) == 1 else ''} {point} (rank {first.rank} where "
        f"{'' if several else 'a '}{tracker} {first.reference_rank}; scaled units 10 mm, 1 deg): {_shown(unseen)}. "
        "The fit would converge and the calibrated URDF be wrong away from the data.")


def _who(rig: Rig | RigStack) -> str:
    """How the refusals name the data: "the data", or the measurement sets together."""
    several, _ = _wording(rig)
    return f"the measurement sets ({', '.join(rig.names)}) together" if several else "the data"


def _refusal(rig: Rig | RigStack, data, directions: tuple[UnseenDirection, ...], message: str) -> IdentifiabilityError:
    """The error of a refused set of directions: ``message``, their largest members, the setup and the fixes."""
    return IdentifiabilityError(message, unidentifiable=tuple(d.terms[0][0] for d in directions),
                                path=rig.setup.path, key="measurement", hint=_unseen_hint(rig, data, directions))


def _shown(directions: tuple[UnseenDirection, ...]) -> str:
    """The first four directions with how weakly they are seen, for a refusal."""
    return "; ".join(f"{d.describe()} ({_seen_how(d)})" for d in directions[:4]) + (
        f"; and {len(directions) - 4} more" if len(directions) > 4 else "")


def _unseen_hint(rig: Rig | RigStack, data=None, directions: tuple[UnseenDirection, ...] = ()) -> str:
    """The fixes of refused directions: the sets' own ways to see more, or a smaller selection."""
    return (f"Add measurements that see {'them' if len(directions) > 1 else 'it'}: "
            f"{'; '.join(_unseen_fixes(rig, data, directions))}. Or estimate a smaller selection "
            "(parameters.estimate without these parameters).")


@dataclass(frozen=True)
class Verdict:
    """What the rank rule of `calib run` says of a design before the fit (`calib analyze` reports it).

    Attributes:
        refusal: The error `calib run` would stop with (exit code 2), or None when it would fit.
        not_seen: The directions the data do not see at all (the prior keeps them at nominal; a warning).
    """

    refusal: IdentifiabilityError | None
    not_seen: tuple[UnseenDirection, ...]

    @property
    def accepted(self) -> bool:
        return self.refusal is None

    def to_text(self) -> str:
        """One paragraph: accepted (with the directions not seen at all), or the refusal and its fix."""
        if self.refusal is not None:
            return f"calib run would refuse these data before the fit: {self.refusal}"
        seen = "calib run would fit these data (its rank rule before the fit accepts them)"
        if not self.not_seen:
            return seen + "."
        return (f"{seen}; {len(self.not_seen)} direction{'s' if len(self.not_seen) > 1 else ''} not seen at all "
                f"stay at nominal: " + "; ".join(d.describe() for d in self.not_seen[:4])
                + (f"; and {len(self.not_seen) - 4} more" if len(self.not_seen) > 4 else "") + ".")

    def as_dict(self) -> dict:
        return {"accepted": self.accepted, "refusal": None if self.refusal is None else self.refusal.message,
                "hint": None if self.refusal is None else self.refusal.hint,
                "not_seen": [d.describe() for d in self.not_seen]}


def verdict(rig: Rig | RigStack, data) -> Verdict:
    """:class:`Verdict` of the rules `calib run` applies before its fit (:func:`refuse_undetermined` for a custom
    selection, then :func:`refuse_unseen`), without logging. The check at the fitted robot
    (:func:`refuse_moved_unseen`) needs the fit and is not in it."""
    from calib.analysis.gauge import select_base

    if rig.preset == "custom":
        try:
            refuse_undetermined(rig, select_base(rig, data))
        except IdentifiabilityError as error:
            return Verdict(error, ())
    blind, error = _unseen(rig, data, unseen_directions(rig, data))
    return Verdict(error, blind)


@single_threaded
def refuse_moved_unseen(stack: RigStack, data: SetsData, calibration: "Calibration") -> None:
    """Raise :class:`IdentifiabilityError` when the data see fewer directions at the fitted robot than at the nominal.

    :func:`refuse_unseen` linearises at the nominal robot. Where every robot along some direction fits the data
    equally well, and the kind declares no such invariance (the Z1's five lengths on one known table: the arm scaled
    about the table's point on the first joint's axis, joint 2's height taking the base's shift and the point's
    offset the last links'), the nominal robot's misfit makes the direction look seen there. At the fit that misfit
    is gone, and with it the sight: the same rule, at the fitted ``[dk; nuisance]`` (the candidates' layout, the
    base set's dependents and the gauge at zero) and the same σ, finds more unseen directions than the blind ones
    before. The fit then moved along them on the start's misfit and the prior alone, and the calibrated URDF can be
    wrong away from the data however well it fits them. A check of the run (:func:`calib.runs.run.calibrate`), after
    :func:`fit_stack`, which it would slow by half on MUKCa's sockets (docs/real-data.md).
    """
    from calib.estimators.problem import Problem  # the estimators' layer, as calib.analysis.gauge imports it

    start = stack.observe(data)
    candidates = Problem(stack, data, observation=start.with_sigmas(start.sigmas, start.sigmas[stack.names[0]]))
    names = stack.parameters.names
    index = {name: i for i, name in enumerate(names)}
    x = candidates.x0.copy()
    for name, value in zip(calibration.rig.parameters.names, calibration.result.dk):
        x[index[name]] = value
    nuisance = candidates.nuisance.names
    fitted = dict(zip(calibration.result.nuisance.names, calibration.result.nuisance_estimate))
    x[len(names):] = [fitted.get(name, x[len(names) + i]) for i, name in enumerate(nuisance)]
    at_fit = unseen_directions(stack, data, problem=candidates, at=x)
    if len(at_fit) <= len(calibration.blind):
        return
    n = len(at_fit) - len(calibration.blind)
    them = "them" if n > 1 else "it"
    raise _refusal(
        stack, data, at_fit,
        f"at the fitted robot {_who(stack)} see {n} direction{'s' if n > 1 else ''} of the {len(stack.parameters)} "
        f"selected parameters fewer than at the nominal one, where the nominal robot's misfit made {them} look seen "
        f"(scaled units 10 mm, 1 deg): {_shown(at_fit)}. The fit moved along {them} with nothing but the prior to "
        f"hold {them}: the calibrated URDF may be wrong away from the data however well it fits them, so nothing is "
        "written.")


def _seen_how(d: UnseenDirection) -> str:
    """How weakly the data see a refused direction, in a few words."""
    if d.symmetry:
        return "the overall scale: no robot that fits the data sees it"
    if math.isinf(d.std):
        return "not seen at all"
    shown = predicted_length(d.std, ".0f")
    return f"predicted {shown}{': not seen' if d.std > UNSEEN_LENGTH else ''}"


def _unseen_fixes(rig: Rig | RigStack, data=None, directions: tuple[UnseenDirection, ...] = ()) -> list[str]:
    """The sets' own ways to see more (a kind's ``unseen_fix(rig, data, directions)``, each set given its own data
    when ``data`` is known), then a second kind of measurement."""
    several, one = _wording(rig)
    rigs = rig.rigs if several else {None: one}
    sets = data.sets if isinstance(data, SetsData) else None
    fixes = []
    for name, each in rigs.items():
        fix = getattr(kind_of(each), "unseen_fix", None)
        if fix is not None:
            own = data if sets is None else (sets.get(name) if name is not None else next(iter(sets.values())))
            text = fix(each, own, directions)
            fixes.append(text if name is None else f"set {name}: {text}")  # the kind names its own table
    return fixes + ["a second kind of measurement"]


__all__ = ["Verdict", "refuse_moved_unseen", "refuse_undetermined", "refuse_unseen", "verdict"]
