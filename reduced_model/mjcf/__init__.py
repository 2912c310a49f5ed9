r"""The engine's statement of a closed-chain mechanism, derived from its MJCF file alone.

:func:`derive_mjcf` reads a MuJoCo model (a file, an XML string, an ``MjSpec`` or a
compiled ``MjModel``) and returns a :class:`DerivedModel` whose ``system`` is the
:class:`~reduced_model.constrained_system.ConstrainedSystem` of the paper's method,
T, Pi, F(q) = 0 and Q, with the actuators' states and inputs, and whose
``parameters`` is the numeric vector that goes with it. The harness can then validate
MuJoCo against the exact dynamics of the user's own model.

The derivation (:mod:`.derive`) runs its stages in order: reading the model and the
support checks (:mod:`.reading`); the coordinates and the symbols (:mod:`.coordinates`,
:mod:`.symbols`); the kinematics (:mod:`.kinematics`, over the trigonometric polynomials
of :mod:`.trigpoly` and :mod:`.vectors`, written as sympy expressions by :mod:`.emit`);
the energies (:mod:`.energies`), tendons (:mod:`.tendons`), dampers (:mod:`.damping`)
and actuators (:mod:`.actuators`); the constraint rows and their rank at the reference
(:mod:`.constraints`, :mod:`.reference`); the choice of the independent coordinates
(:mod:`.independent`); what the harness must watch (:mod:`.watch`). Its results are the
records of :mod:`.records`.

What is read
------------
Only the compiled model's static data, through MuJoCo's parser and compiler
(``mujoco.MjModel.from_xml_path`` / ``from_xml_string`` / ``MjSpec.compile``):

* the kinematic tree: ``body_parentid``, ``body_pos``, ``body_quat``, ``body_weldid``,
  ``body_rootid``, ``body_mocapid``;
* inertias: ``body_mass``, ``body_ipos``, ``body_iquat``, ``body_inertia``,
  ``body_gravcomp``;
* joints: ``jnt_type``, ``jnt_axis``, ``jnt_pos``, ``jnt_bodyid``, ``jnt_qposadr``,
  ``jnt_dofadr``, ``qpos0``, ``qpos_spring``, ``jnt_stiffness``, ``jnt_stiffnesspoly``,
  ``jnt_springyield``, ``jnt_limited``, ``jnt_range``, ``jnt_margin``,
  ``jnt_actfrclimited``/``jnt_actfrcrange``; ``dof_damping``, ``dof_dampingpoly``,
  ``dof_armature``, ``dof_frictionloss``;
* equalities: ``eq_type``, ``eq_obj1id``/``eq_obj2id``, ``eq_objtype``, ``eq_data``,
  ``eq_active0``, ``eq_solref``/``eq_solimp``;
* tendons: ``tendon_adr``/``tendon_num``, ``wrap_type``/``wrap_objid``/``wrap_prm``,
  ``tendon_stiffness(poly)``, ``tendon_lengthspring``, ``tendon_damping(poly)``,
  ``tendon_armature``, ``tendon_frictionloss``, ``tendon_length0``, limits;
* actuators: ``actuator_trntype``/``trnid``, ``gear``, ``dyntype``/``gaintype``/
  ``biastype`` and their ``prm``, ``ctrlrange``/``ctrllimited``,
  ``forcerange``/``forcelimited``, ``actuator_damping``, ``actuator_armature``,
  ``ctrladr``/``ctrlnum``/``ctrlspec``, ``outadr``, ``delay``, ``history`` (nsample),
  ``actnum``/``actadr``, ``actlimited``/``actrange``, ``actearly``, the dcmotor's
  compiled parameters; keyframes' ``key_act``;
* ``opt`` (gravity, flags, timestep, integrator, solver), keyframes, geoms' contact
  filters (``contype``/``conaffinity``, ``exclude_signature``, ``pair_*``) and names.

What is not read, and never called
----------------------------------
The derivation calls none of MuJoCo's kinematics or dynamics (``mj_kinematics``,
``mj_forward``, ``mj_fullM``, ``mj_comPos``, ...): every position, rotation, mass
matrix entry and force below is computed here from the static data. (The tests use
those functions as an independent check.) Sensors, cameras, lights, rendering and
visual geoms do not enter the dynamics and are ignored.

MuJoCo's conventions followed (and where they come from)
--------------------------------------------------------
Each stage's module states the conventions it follows, with their sources in MuJoCo's
code and documentation: :mod:`.kinematics` (``mj_kinematics``: body, joint, inertial and
site frames), :mod:`.energies` (the mass matrix with its armatures, springs, gravity and
gravcomp), :mod:`.damping` (polynomial damping), :mod:`.constraints` (``connect``,
``weld``, ``joint`` and ``tendon`` equalities, as ``mj_instantiateEquality``),
:mod:`.tendons` (fixed and spatial lengths) and :mod:`.actuators` (``mj_fwdActuation``:
gains, biases, the control clamp, the force clamps, MuJoCo's dcmotor and the harness's
DC motor).

What is supported, and what is refused
--------------------------------------
Hinge and slide joints in a tree with armature, damping, stiffness, springref and
frictionloss (dry friction, :attr:`DerivedModel.frictions`: the exact model's switching
rows, :mod:`reduced_model.dry_friction`; tendons' frictionloss too);
loops closed by ``connect`` (body or site form) and ``weld``; ``joint`` and
``tendon`` equalities; fixed and spatial tendons through sites; gravity (and
gravcomp); ``motor``/``position``/``general`` actuators with fixed or affine gain and
none or affine bias, without dynamics or with an activation of dyntype integrator,
filter or filterexact (``position`` with ``timeconst``, ``cylinder``, ``intvelocity``;
``actrange`` and ``actearly``: :mod:`.actuators`); the plain dcmotor and the harness's
DC motor. Everything else
that would change the motion raises :class:`UnsupportedModelError` with one line
naming the element: ball and free joints in the mechanism (a kinematic tree that
holds one and is coupled to nothing else by an equality, tendon or actuator, e.g. a
free object in the scene, is left out and reported in ``DerivedModel.excluded``),
flex, plugins, tendons wrapping geoms or through pulleys (when they
carry anything), other actuator dynamics (muscle)/gains/biases/transmissions, actuator
delay and nsample,
dcmotor options beyond the plain voltage-driven motor, polynomial damping v|v|,
spring deadbands and plasticity, fluid forces, mocap bodies in the mechanism.

Checks before the run (here) and during it (the harness)
--------------------------------------------------------
Here: the support checks above; the constraint rows' rank at the reference
configuration (redundant rows dropped, :attr:`DerivedModel.dropped_rows`); condition
(3), det dF/dq_d != 0, at the reference for the independent coordinates chosen or
named (:attr:`DerivedModel.condition`); the reference's own loop residual, joint values
against their limits there, and which geom pairs can collide at all. During a run,
case by case (the harness): the joint and tendon limits
(:attr:`DerivedModel.limits`) as unilateral constraints of the exact model (the
harness's hybrid integration, :mod:`reduced_model.unilateral`), how long an actuator's
``forcerange`` or a joint's or tendon's ``actuatorfrcrange``
(:attr:`DerivedModel.force_limits`) clamps (the exact model clamps as MuJoCo does:
:func:`~reduced_model.mjcf.actuators.clip`, ``Min``/``Max`` in the forces), whether a
contact occurs (``mjData.ncon``; candidates in :attr:`DerivedModel.contacts`), and
whether condition (3) keeps holding along the motion (the engine's B(q)).

Numbers, expression size
------------------------
Every number in the expressions is a parameter symbol, its value a double in
:attr:`DerivedModel.parameters` (exact integers are written as integers), so no double
is printed into generated code (sympy prints Floats with 15 digits). The model's own
numbers (stiffness, damping, gear, gains, polynomial coefficients, qpos0, ...) are
parameters under names that say where they come from (:attr:`DerivedModel.parameter_info`);
the kinematic coefficients of the mass matrix, the gravity potential and the loop
closures are doubles computed here from the model's numbers, once (as MuJoCo computes
its own from the same numbers at run time, in another order), and passed through the
parameter vector unchanged.

Positions, rotations and mass-matrix entries are built as trigonometric polynomials in
the joint coordinates (complex Fourier coefficients over the hinge angles, polynomials
in the slides): a product of rotations about one axis composes its angles exactly (the
cross terms cancel and are dropped at round-off, see :data:`.trigpoly.PRUNE`), so a
planar chain's entries come out as short sums of cos/sin of angle sums, and the mass
matrix is assembled from each body's Jacobian in its own frame, where only the joints
between a joint and the body enter. A weld's rotation rows are written as unexpanded
sums of products of the two rotations' entries (expanded, a spatial loop's relative
rotation has hundreds of frequencies).

Measured (``tests/test_mjcf_import.py``, 2 cores): agreement with MuJoCo and with the
hand-written models at 1e-16..1e-15 relative; the synthetic planar 12-joint, 2-loop
model (11 hinges, a slide, springs, a spatial tendon, a motor and a DC motor) derives
in 0.3 s and the engine generates its code in ~14 s cold. A fully spatial variant (hinge
axes cycling through y, x, z; m = 6) takes ~46 s cold without the DC motor; with it,
the engine's NumericModel also forms the symbolic B(q) (``actuator_rates_reduced``,
det and ``sp.simplify`` of the 6 x 6 dF/dq_d, for the linear coefficients of the
actuator states even when ``shulgin="projected"``), which takes more than ten minutes:
an engine cost, not this package's.
"""

from .derive import derive_mjcf
from .independent import IndependentChoiceError
from .reading import UnsupportedModelError, load_model
from .records import (ActuatorInfo, ConstraintRow, ContactInfo, Coordinate, DerivedModel,
                      DroppedRow, ForceLimit, FrictionInfo, LimitInfo, ModelSettings, ParameterInfo,
                      ReferenceInfo, TendonInfo, shulgin_terms)

__all__ = [
    "derive_mjcf", "DerivedModel", "UnsupportedModelError", "IndependentChoiceError",
    "Coordinate", "ConstraintRow", "DroppedRow", "ActuatorInfo", "TendonInfo", "LimitInfo",
    "FrictionInfo",
    "ForceLimit", "ContactInfo", "ModelSettings", "ReferenceInfo", "ParameterInfo",
    "load_model", "shulgin_terms",
]
