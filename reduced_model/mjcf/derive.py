"""The derivation: :func:`derive_mjcf` runs the stages in order."""

from __future__ import annotations

import re
from typing import Sequence

import numpy as np
import sympy as sp

from ..constrained_system import ConstrainedSystem
from .actuators import actuator_symbols, actuator_terms
from .constraints import constraint_rows, keep_independent_rows, values_at_reference
from .context import Context
from .coordinates import Coordinates
from .damping import damping_forces
from .emit import Emitter
from .energies import gravcomp_forces, kinetic_terms, potential_terms, tendon_armature_terms
from .independent import actuated_coordinates, choose_independent
from .kinematics import Kinematics
from .reading import Reader, load_model
from .records import Coordinate, DerivedModel, ReferenceInfo
from .reference import Reference
from .symbols import Names, ParameterTable
from .tendons import tendon_lengths
from .watch import contacts, force_limits, frictions, limits


def derive_mjcf(source, *, reference: str | None = None,
                independent: Sequence[str] | None = None, shulgin: str | None = None,
                rank_tol: float | None = None, name: str | None = None) -> DerivedModel:
    """Derive the engine's statement of a closed-chain mechanism from its MJCF model.

    Parameters
    ----------
    source : str, pathlib.Path, mujoco.MjSpec or mujoco.MjModel
        An MJCF file, an XML string (starting with ``<``), a spec (compiled here) or a
        compiled model. Only its static data are read (see the package docstring).
    reference : str, optional
        Keyframe whose qpos is the reference configuration; default ``qpos0``. The
        constraint rows' rank, the choice of independent coordinates and condition (3)
        are decided there.
    independent : sequence of str, optional
        Joint names of the n independent coordinates. Refused (IndependentChoiceError,
        naming them) when condition (3) fails at the reference. Default: chosen by a
        column-pivoted QR of the kept rows' Jacobian there (actuated coordinates are
        taken as dependent only when needed: their columns are weighted 1e-3 in the
        pivot search), for the best-conditioned dF/dq_d.
    shulgin : {"symbolic", "projected"}, optional
        How the engine evaluates Shulgin's form (see ConstrainedSystem); default
        ``"symbolic"`` for one dependent coordinate, ``"projected"`` for more.
    rank_tol : float, optional
        Relative tolerance of the rank decision: a row is redundant when its pivot
        |R_kk| <= rank_tol |R_00| in the column-pivoted QR of the (row-scaled)
        Jacobian's transpose. Default max(rows, coordinates) * eps (round-off: only
        rows that are exactly dependent at the reference). Raise it (say 1e-4) for a
        model that is planar only to a few digits, where a nearly dependent row would
        otherwise lock the mechanism; the ratios are reported.
    name : str, optional
        The system's name (cache key and reports); default ``mjcf-<model name>``.

    Returns
    -------
    DerivedModel

    Raises
    ------
    UnsupportedModelError
        One line naming the first unsupported element.
    IndependentChoiceError
        A named choice that fails condition (3) at the reference.
    ValueError
        An unknown keyframe or joint name, or a model without any constraint row.
    """
    model = load_model(source)
    reader = Reader(model)
    scope = reader.check()
    kinds = {a: reader.actuator_kind(a) for a in scope.actuators}

    # Names are taken in this order (the coordinates, their velocities, the actuators'
    # inputs and currents, then the parameters as the stages below ask for them), so the
    # order of the stages fixes every symbol's name and the parameter vector's order.
    names = Names()
    coords = Coordinates(model, reader, scope.joints, names)
    act_symbols = actuator_symbols(reader, scope.actuators, kinds, names)
    params = ParameterTable(names)
    ctx = Context(model, reader, coords, params, Emitter(coords, params),
                  Kinematics(model, coords, scope.bodies))

    kinetic = kinetic_terms(ctx, scope.bodies)
    tendons, lengths = tendon_lengths(ctx, scope.roles)
    kinetic += tendon_armature_terms(ctx, lengths)
    potential = potential_terms(ctx, scope.bodies, lengths)
    forces = damping_forces(ctx, lengths)
    acts = actuator_terms(ctx, scope.actuators, kinds, act_symbols, lengths,
                          gravcomp_forces(ctx, scope.bodies))
    kinetic += acts.kinetic
    for q, f in acts.forces:
        forces[q].append(f)
    rows = constraint_rows(ctx, scope.equalities, lengths)

    ref = Reference(model, reader, reference, coords, params)
    if not rows.records:
        raise ValueError(f"model {reader.model_name!r}: no active equality constraint: the "
                         "engine's ConstrainedSystem needs at least one constraint row (a closed "
                         "loop, a joint or tendon equality)")
    J_ref, F_ref = values_at_reference(rows, ctx, ref)
    rank = keep_independent_rows(rows, J_ref, rank_tol, reader.model_name, ref.name)
    choice = choose_independent(
        rank.scaled[rank.kept], coords,
        actuated_coordinates(model, reader, scope.actuators, coords, lengths), independent,
        rank.tolerance, reader.model_name, ref.name)
    ind, dep = choice.independent, choice.dependent
    order = ind + dep

    q, v = coords.q, coords.v
    system = ConstrainedSystem(
        name=name or "mjcf-" + re.sub(r"\W", "_", reader.model_name or "model"),
        independent=tuple(q[k] for k in ind),
        dependent=tuple(q[k] for k in dep),
        velocities=dict(zip(q, v)),
        kinetic_energy=sp.Add(*kinetic),
        potential_energy=sp.Add(*potential),
        constraints=tuple(rows.exprs[k] for k in rank.kept),
        parameters=tuple(params.symbols),
        forces={s: sp.Add(*f) for s, f in forces.items() if f},
        actuator_states=tuple(acts.states),
        actuator_rates=tuple(acts.rates),
        inputs=tuple(acts.inputs),
        actuator_ranges=tuple(a.actrange for a in acts.infos if a.state is not None),
        shulgin=shulgin or ("symbolic" if len(dep) == 1 else "projected"),
    )
    coordinates = tuple(Coordinate(
        joint=coords[k].name, joint_id=coords[k].joint_id, kind=coords[k].kind,
        symbol=q[k], velocity=v[k], qposadr=coords[k].qposadr, dofadr=coords[k].dofadr,
        qpos0=coords[k].qpos0, independent=k in ind) for k in order)
    return DerivedModel(
        system=system, parameters=params.vector(), parameter_info=params.info(),
        coordinates=coordinates,
        joint_symbols={c.joint: c.symbol for c in coordinates},
        reference=ReferenceInfo(ref.name, ref.qpos, ref.q[order],
                                float(np.max(np.abs(F_ref[rank.kept]))),
                                _reference_states(model, ref, acts.infos)),
        constraint_rows=tuple(rows.records[k] for k in rank.kept),
        dropped_rows=tuple(rank.dropped), rank_tolerance=rank.tolerance,
        independent=tuple(coords[k].name for k in ind),
        dependent=tuple(coords[k].name for k in dep),
        independent_choice=choice.how, condition=choice.condition,
        actuators=tuple(acts.infos), tendons=tuple(tendons),
        limits=tuple(limits(model, reader, coords, lengths, ref)),
        force_limits=tuple(force_limits(model, reader, coords, lengths, acts.infos,
                                              acts.clamps)),
        contacts=contacts(reader), settings=reader.settings(),
        excluded=tuple(scope.notes), nq=int(model.nq), nv=int(model.nv),
        row_scale=tuple(float(rank.scale[k]) for k in rank.kept),
        frictions=tuple(frictions(model, reader, coords, lengths)),
        _kinematics=ctx.kinematics)


def _reference_states(model, ref, infos) -> np.ndarray:
    """The actuator states at the reference: an activation's ``act`` there (the
    keyframe's), a DC motor's current 0 (the harness starts every motor at rest)."""
    out = []
    for a in infos:
        if a.state is None:
            continue
        act = (float(ref.act[int(model.actuator_actadr[a.actuator_id])])
               if a.activation is not None else 0.0)
        out.append(act)
    return np.array(out, dtype=float)
