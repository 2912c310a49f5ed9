"""The neck linkage of MuJoCo Menagerie's ToddlerBot 2XC (mjcf/menagerie/toddlerbot_2xc/).

``neck.xml`` is the neck cut out of ``toddlerbot_2xc.original.xml`` (the file as read, kept
unchanged) with the torso welded to the world and the mesh geoms removed;
``neck_nofriction.xml`` is the same with frictionloss removed, a derived test model. The
folder's README lists the source commits and every change. Checked here:

- the copies load on their own, without meshes;
- their bodies, joints, sites, equalities, actuators and options equal those of the same
  elements of the original as MuJoCo compiles it with its mesh geoms, meshes and the contact
  pairs naming them removed by MjSpec (every moving body there has an explicit <inertial>,
  so nothing came from a mesh): exactly, differences of 0;
- the as-shipped neck derives with a dry-friction row on every hinge, at its bound;
- the friction-free variant: at the importer's default (round-off) rank tolerance it is
  refused (the loops are closed only to the file's 1e-8 m rounding, so the pitch linkage's
  over-constraint is a pivot of ~1e-8, not of round-off); with ``rank_tol=1e-5`` it derives
  with 2 independent coordinates, and its mass matrix equals ``mj_fullM`` at assembled
  configurations to 1e-12 relative, with MuJoCo's own loop residual, dropped rows included,
  at the file's rounding level there.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from reduced_model.mjcf import derive_mjcf, load_model
from test_mjcf_import import MENAGERIE, RTOL, _rel

FOLDER = MENAGERIE / "toddlerbot_2xc"
ORIGINAL = FOLDER / "toddlerbot_2xc.original.xml"
NECK = FOLDER / "neck.xml"
NOFRICTION = FOLDER / "neck_nofriction.xml"

BODIES = ("torso", "neck_yaw_gear_drive", "neck_yaw_link", "head", "neck_pitch_plate",
          "neck_rod", "neck_rod_2")
JOINTS = ("neck_yaw_drive", "neck_yaw_driven", "neck_pitch", "neck_pitch_act",
          "neck_pitch_front", "neck_pitch_back")
ACTUATORS = ("neck_yaw_drive", "neck_pitch_act")

#: The rank tolerance under which the friction-free neck derives: the pitch linkage's
#: fourth loop row is a combination of the others to a pivot ratio of 1.03e-8, and the
#: y row of the front loop's second connect to 4.5e-7 (the 3e-8 m opening of the loop at
#: qpos0, turned by the yaw); every genuine row is above 1e-3.
RANK_TOL = 1e-5


def _original_without_meshes() -> mujoco.MjModel:
    """The original as MuJoCo compiles it with its mesh geoms, meshes and the contact pairs
    that name a removed geom deleted (MjSpec); no mesh file is needed."""
    spec = mujoco.MjSpec.from_file(str(ORIGINAL))
    meshed = {g.name for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH}
    for pair in list(spec.pairs):
        if pair.geomname1 in meshed or pair.geomname2 in meshed:
            spec.delete(pair)
    for geom in list(spec.geoms):
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    return spec.compile()


@pytest.fixture(scope="module")
def original():
    return _original_without_meshes()


def _name(model, objtype, index):
    return mujoco.mj_id2name(model, objtype, int(index))


def test_the_folder_carries_provenance_and_the_copies_load_alone():
    for required in ("LICENSE", "README.md", ORIGINAL.name, NECK.name, NOFRICTION.name):
        assert (FOLDER / required).is_file(), required
    readme = (FOLDER / "README.md").read_text()
    assert "bf756430b615819654b640f321c71ba5c3ebeef8" in readme      # the source commit
    # Every body that moves on a joint has an explicit <inertial> in the original, so its
    # mass and inertia never came from a mesh.
    root = ET.parse(ORIGINAL).getroot()
    for body in root.iter("body"):
        if body.find("joint") is not None or body.find("freejoint") is not None:
            assert body.find("inertial") is not None, body.get("name")
    for path in (NECK, NOFRICTION):
        model = mujoco.MjModel.from_xml_path(str(path))
        assert model.nmesh == 0 and model.njnt == 6 and model.nv == 6 and model.nq == 6
        assert model.nu == 2 and model.neq == 5 and model.ntendon == 0
        assert [model.body(k).name for k in range(1, model.nbody)] == list(BODIES)
        assert model.body("torso").parentid[0] == 0 and model.body("torso").jntnum[0] == 0


@pytest.mark.parametrize("path", [NECK, NOFRICTION], ids=["neck", "neck_nofriction"])
def test_the_neck_equals_the_original(original, path):
    """Inertias, frames, joints, sites, equalities, actuators and options of the neck's
    elements equal the original's (the friction-free copy: all but frictionloss)."""
    copy = mujoco.MjModel.from_xml_path(str(path))
    for b in BODIES:
        for field in ("mass", "inertia", "ipos", "iquat", "pos", "quat"):
            np.testing.assert_array_equal(getattr(copy.body(b), field),
                                          getattr(original.body(b), field), err_msg=(b, field))
    for j in JOINTS:
        a, b = original.joint(j), copy.joint(j)
        assert _name(original, mujoco.mjtObj.mjOBJ_BODY, a.bodyid[0]) == \
            _name(copy, mujoco.mjtObj.mjOBJ_BODY, b.bodyid[0])
        for field in ("type", "range", "limited", "axis", "pos", "stiffness", "margin",
                      "solref", "solimp"):
            np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=(j, field))
        assert copy.qpos0[b.qposadr[0]] == original.qpos0[a.qposadr[0]]
        for field in ("dof_damping", "dof_armature"):
            assert getattr(copy, field)[b.dofadr[0]] == getattr(original, field)[a.dofadr[0]]
        friction = original.dof_frictionloss[a.dofadr[0]]
        assert friction > 0
        assert copy.dof_frictionloss[b.dofadr[0]] == (friction if path == NECK else 0.0)
    for k in range(copy.nsite):
        site = copy.site(k).name
        np.testing.assert_array_equal(copy.site(site).pos, original.site(site).pos)
        np.testing.assert_array_equal(copy.site(site).quat, original.site(site).quat)
    # the neck's equalities are the original's first five, in order
    for e in range(copy.neq):
        objtype = mujoco.mjtObj(int(copy.eq_objtype[e]))
        assert objtype == mujoco.mjtObj(int(original.eq_objtype[e]))
        for obj in ("eq_obj1id", "eq_obj2id"):
            kind = objtype if objtype == mujoco.mjtObj.mjOBJ_SITE else mujoco.mjtObj.mjOBJ_JOINT
            assert _name(copy, kind, getattr(copy, obj)[e]) == \
                _name(original, kind, getattr(original, obj)[e])
        for field in ("eq_type", "eq_data", "eq_solref", "eq_solimp", "eq_active0"):
            np.testing.assert_array_equal(getattr(copy, field)[e], getattr(original, field)[e])
    for name in ACTUATORS:
        a, b = original.actuator(name), copy.actuator(name)
        for field in ("trntype", "gear", "ctrlrange", "ctrllimited", "forcerange", "forcelimited",
                      "gaintype", "gainprm", "biastype", "biasprm", "dyntype", "dynprm"):
            np.testing.assert_array_equal(getattr(b, field), getattr(a, field), err_msg=(name, field))
        assert _name(copy, mujoco.mjtObj.mjOBJ_JOINT, b.trnid[0]) == name
        # as shipped: the motors are in no class, so the `toddlerbot` class's
        # ctrlrange (-10, 10) does not reach them: no control or force range
        assert not b.ctrllimited[0] and not b.forcelimited[0]
    for field in ("timestep", "integrator", "gravity", "solver", "iterations", "tolerance",
                  "cone", "impratio", "disableflags", "enableflags"):
        np.testing.assert_array_equal(getattr(copy.opt, field), getattr(original.opt, field))


def test_the_as_shipped_neck_derives_with_its_dry_friction_on_every_joint():
    """frictionloss is the exact model's dry friction now: the as-shipped neck derives (at
    the rank tolerance its rounding needs) with one friction row per hinge, each bound the
    file's own (MuJoCo's compiled dof_frictionloss), and the same coordinates as the
    friction-free variant."""
    dm = derive_mjcf(NECK, rank_tol=RANK_TOL)
    model = load_model(NECK)
    bounds = {fr.name: fr.bound for fr in dm.frictions}
    want = {j: float(model.dof_frictionloss[model.jnt_dofadr[
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)]]) for j in JOINTS}
    assert bounds == want and all(v > 0 for v in want.values())
    plain = derive_mjcf(NOFRICTION, rank_tol=RANK_TOL)
    assert [c.joint for c in dm.coordinates] == [c.joint for c in plain.coordinates]
    assert not plain.frictions


def test_the_friction_free_neck_is_refused_at_the_default_rank_tolerance():
    """At round-off tolerance the pitch linkage's over-constraint (a pivot of 1e-8, the
    file's rounding) counts as independent: 6 rows on 6 coordinates, no freedom left."""
    with pytest.raises(ValueError) as info:
        derive_mjcf(NOFRICTION)
    message = str(info.value)
    assert "6 independent constraint rows on 6 coordinates" in message
    assert "no degree of freedom is left" in message and "\n" not in message
    # The refusal names the widest gap in the pivots (the genuine rows end at 0.23, the
    # file's rounding starts at 4.5e-7) and the tolerance in it that leaves 2 freedoms.
    assert "between 0.23 and 4.5e-07" in message, message
    assert "--rank-tol) = 0.0003 drops 2 of them and leaves 2 degree(s)" in message, message


def test_the_command_line_takes_the_rank_tolerance_the_refusal_suggests(tmp_path):
    """`--rank-tol` reaches the derivation and the declaration check (MuJoCo's own rank of
    its equality rows at qpos0, counted at the same tolerance: 6 - 4 = 2 freedoms); a
    value outside (0, 1) is one line naming it, exit 2."""
    from helpers.cli import run_cli
    res = run_cli("params", "--mjcf", NOFRICTION, "--rank-tol", "3e-4")
    assert res.returncode == 0, res.stderr
    assert "independent coordinates neck_yaw_drive, neck_pitch_act" in res.stdout, res.stdout
    res = run_cli("validate", "--mjcf", NOFRICTION, "--cases", "2", "--out", tmp_path / "r")
    assert res.returncode == 2 and "argument --mjcf:" in res.stderr
    assert "--rank-tol) = 0.0003" in res.stderr
    for bad in ("2", "0", "x"):
        res = run_cli("validate", "--mjcf", NOFRICTION, "--rank-tol", bad, "--out",
                      tmp_path / "r")
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert res.stderr.startswith("harness validate: error: argument --rank-tol: "), res.stderr
    assert not (tmp_path / "r").exists()


def test_the_friction_free_neck_derives_with_two_freedoms_and_matches_mj_fullM():
    dm = derive_mjcf(NOFRICTION, rank_tol=RANK_TOL)
    assert dm.system.m == 4 and dm.system.n == 2
    assert [c.joint for c in dm.coordinates[:2]] == ["neck_yaw_drive", "neck_pitch_act"]
    assert set(dm.independent) == {"neck_yaw_drive", "neck_pitch_act"} and dm.condition > 0.1
    assert max(d.ratio for d in dm.dropped_rows) < 1e-6
    assert {lim.name for lim in dm.limits} == set(JOINTS)
    assert not dm.force_limits and not dm.contacts.candidate_pairs
    model = load_model(NOFRICTION)
    data = mujoco.MjData(model)
    nm = dm.numeric()
    n = dm.system.n
    # the independent coordinates moved inside their ranges, assembled by continuation
    # from qpos0 (ten steps) so that each stays on qpos0's branch: a single Newton solve
    # from 1 rad away can land on the branch with a rod flipped, where the kept rows hold
    # and the dropped ones do not
    offsets = np.array([[0.3, 0.2], [-0.5, -0.3], [1.0, 0.6], [-1.2, 0.9]])
    q = np.tile(dm.reference.coordinates, (4, 1))
    for step in np.linspace(0.1, 1.0, 10):
        q[:, :n] = dm.reference.coordinates[:n] + step * offsets
        q, residual = nm.close_constraints(q, dm.parameters)
        assert residual.max() < 1e-14
    dofs = [c.dofadr for c in dm.coordinates]
    for k in range(4):
        data.qpos[:] = dm.to_mujoco(q[k:k + 1])[0][0]
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        assert _rel(nm.full_mass(q[k:k + 1], dm.parameters)[0], M[np.ix_(dofs, dofs)]) < RTOL
        # every loop row, the dropped ones too, is closed in MuJoCo's kinematics to the
        # level of the file's own rounding (3e-8 m at qpos0)
        eq = [r for r in range(data.nefc)
              if data.efc_type[r] == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
        assert np.abs(data.efc_pos[eq]).max() < 2e-7


def test_the_watch_measures_condition_3_as_the_derivation_chose_the_coordinates():
    """The derivation picks the dependent coordinates on rows scaled per equality (the
    connects' rows in m, the yaw gear's in rad); the watch along a run divides the rows by
    the same scales, so at the reference it reads the derivation's own 0.16, not the 0.0068
    of the unscaled rows that made every case of the neck `near_singular` at once."""
    from harness.api.reading import mechanism_of_file
    from harness.runs import conditioning
    from harness.forms import numeric_model
    mechanism = mechanism_of_file({"mjcf": str(NOFRICTION), "rank_tol": "3e-4"})
    dm = derive_mjcf(NOFRICTION, rank_tol=3e-4)
    nm = numeric_model(mechanism)
    q = np.asarray(dm.reference.coordinates, dtype=float)[None]
    p = mechanism.model.parameter_vector(mechanism.preset())
    scaled = conditioning(nm, q, p, mechanism.model.constraint_scale)[0]
    # the same SVD of the same matrix, up to round-off
    assert scaled == pytest.approx(dm.condition, rel=1e-12)
    assert dm.condition > 0.1 and conditioning(nm, q, p)[0] < 0.01
