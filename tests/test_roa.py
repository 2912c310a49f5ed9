"""`harness roa`: the bisection finds the boundary a dense scan finds, MuJoCo and the
redundant model agree on every ray, and the textbook model does not; the search widens
on its own up to --s-max, and a region still converging there is reported as a lower
bound in every headline."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from helpers.cli import run_cli

from harness.comparison import compare_pair
from harness.mechanisms import get_mechanism
from harness.outputs.roa_files import _figure, roa_bound_note, roa_doc, roa_header, roa_table
from harness.pipeline.config import SweepConfig
from harness.studies import roa as roa_module
from harness.studies.roa import S_MAX, RoaConfig, converges, run_roa
from harness.studies.validate import run_validation
from reduced_model.errors import ArgumentError
from reduced_model.mechanisms.ballbeam import PRESETS

P = PRESETS["quanser"]
STAND = get_mechanism("ballbeam")
FIVEBAR = get_mechanism("fivebar")


def _config(**kw) -> SweepConfig:
    return SweepConfig(mechanism=STAND, params=P, params_label="quanser", **kw)


@pytest.fixture(scope="module")
def study():
    vc = _config(models=("mujoco", "redundant", "linearized"))
    return run_roa(RoaConfig(vc, plane=("r", "theta"), rays=6, tolerance=0.04))


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_horizon_comes_from_the_slowest_pole(study):
    # Closed-loop poles -2.08 +- 2.01j (slowest), -24.2, ...: T = 10 / 2.08 = 4.81 s.
    assert study.slowest_pole.real == pytest.approx(-2.0795, abs=1e-3)
    assert study.horizon == pytest.approx(10 / 2.0795, abs=0.01)


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_bisection_matches_a_dense_scan_on_one_ray(study):
    """Ray 0 (r - r0 > 0, theta at the equilibrium) for the redundant model: the first
    failing amplitude of a 61-point scan up to the ray's cap brackets the boundary."""
    vc = study.config.validate
    q0, v0, x0 = vc.nominal
    n = STAND.n_independent
    start = np.concatenate([q0[:n], v0[:n], x0])          # r, theta, r_dot, theta_dot, i
    s = np.linspace(0.02, study.cap[0], 61)
    x = np.tile(start, (len(s), 1))
    x[:, 0] += s * study.scales[0]
    ok = converges(vc, "redundant", x, study.horizon)
    assert ok[0] and not ok.all()
    first_fail = s[np.argmin(ok)]
    last_ok = s[np.argmin(ok) - 1]
    assert ok[:np.argmin(ok)].all()            # monotone along this ray
    radius = study.radius["redundant"][0]
    # The boundary lies in [last_ok, first_fail]; the bisection's answer converges and
    # lies within its tolerance of that bracket.
    assert last_ok - study.config.tolerance - 1e-12 <= radius <= first_fail + 1e-12, \
        (radius, last_ok, first_fail)


@pytest.mark.slow      # the study fixture: 6 rays bisected on 3 models, ~50 s
def test_mujoco_and_redundant_agree_and_the_textbook_model_differs(study):
    d = study.as_json()
    assert d["disagreement"]["mujoco~redundant"]["rays_disagreeing"] == []
    np.testing.assert_allclose(study.radius["mujoco"], study.radius["redundant"],
                               atol=2 * study.config.tolerance)
    # The linearized-constraint model's region is larger where the ball runs towards
    # the chute's far end (rays 0 and 5 here: 1.64 against 1.54 on ray 0, observed).
    lin = d["disagreement"]["mujoco~linearized"]
    assert lin["rays_disagreeing"] and lin["symmetric_difference_share"] > 0.01
    assert study.area("linearized") > study.area("mujoco")
    assert all(not v for v in study.not_monotone.values())
    # None of these 6 rays (0, 60, ... 300 degrees) converges at s = 3 short of the
    # chute's ends: nothing widens, the areas are the regions' (no lower bound).
    assert not any(study.area_is_lower_bound(m) for m in study.radius)


@pytest.mark.parametrize("args,arg", [(("--plane", "r,r"), "--plane"),
                                      (("--rays", "2"), "--rays"),
                                      (("--tolerance", "0"), "--tolerance"),
                                      (("--s-max", "20.5"), "--s-max"),
                                      (("--models", "redundant"), "--models")])
def test_bad_input(tmp_path, args, arg):
    res = run_cli("roa", *args, cwd=tmp_path)
    assert res.returncode == 2 and arg in res.stderr and not list(tmp_path.iterdir())


def test_s_max_is_one_rule_on_the_config_and_its_default_is_the_widest():
    """RoaConfig holds the rule (0, 20]; the default is its top, and --help says how the
    search widens up to it."""
    vc = _config(models=("mujoco", "redundant"))
    assert RoaConfig(vc, plane=("r", "theta")).s_max == S_MAX == 20.0
    for bad in (0.0, -1.0, 20.5, float("nan")):
        with pytest.raises(ArgumentError) as exc:
            RoaConfig(vc, plane=("r", "theta"), s_max=bad)
        assert exc.value.argument == "s_max"
    text = " ".join(run_cli("roa", "--help").stdout.split())
    assert "(default 20)" in text and "starts at 3 and doubles" in text, text


# ----------------------------------------------------------------------------- the widening
#: A boundary per ray of the model's own (s), to check the widening's bookkeeping without
#: simulating: 8 rays of the five-bar's (theta1, theta4) plane, 45 degrees apart, whose
#: starts are healthy up to s = 20 on rays 1-5 and near-singular beyond s = 3.831 (rays 0,
#: 6) and 2.634 (ray 7). Ray 1 converges beyond s_max for MuJoCo only.
SYNTHETIC = {"mujoco": np.array([10.0, 25.0, 15.0, 2.0, 5.0, 0.5, 100.0, 2.0]),
             "redundant": np.array([10.0, 8.0, 15.0, 2.0, 5.0, 0.5, 100.0, 2.0])}


@pytest.fixture(scope="module")
def widened():
    """(the study on SYNTHETIC boundaries, the runs asked for: (model, ray, s))."""
    vc = SweepConfig(mechanism=FIVEBAR, params=FIVEBAR.preset(), params_label="default",
                     models=("mujoco", "redundant"))
    config = RoaConfig(vc, plane=("theta1", "theta4"), rays=8, tolerance=0.05)
    runs = config.runs_config()
    names = list(FIVEBAR.independent_names)
    q, qd, x0 = runs.nominal
    base = np.concatenate([q, qd, x0])[[FIVEBAR.column[n] for n in names]]
    asked = []

    def fake(config, model, x, horizon, progress=None, attempt=0):
        u = (x - base)[:, names.index("theta1")] / 0.1          # both half-widths 0.1 rad
        v = (x - base)[:, names.index("theta4")] / 0.1
        s = np.hypot(u, v)
        ray = np.where(s < 1e-12, 0, np.round(np.arctan2(v, u) / (np.pi / 4)).astype(int) % 8)
        asked.extend(zip([model] * len(s), ray.tolist(), s.tolist()))
        return s < SYNTHETIC[model][ray]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(roa_module, "converges", fake)
        result = run_roa(config)                     # inline: the fake is what runs
    return result, asked


def test_the_search_widens_until_a_failure_a_physical_limit_or_s_max(widened):
    result, _ = widened
    tol = result.config.tolerance
    # Where the start's health ends: near-singular at 3.831 (rays 0, 6) and 2.634 (ray 7),
    # found by the scan and its bisection (to 1e-9; the 32-ray study found the same).
    np.testing.assert_allclose(result.cap[[0, 6, 7]], [3.8312, 3.8312, 2.6337], atol=1e-4)
    assert [result.cap_reason[k] for k in (0, 6, 7)] == ["near_singular"] * 3
    # The search's end elsewhere: s_max on rays 1 and 2 (3 -> 6 -> 12 -> 20), 6 on ray 4
    # (converging at 3, failing at 6), 3 where every model failed within (0, 3].
    assert list(result.cap[1:6]) == [20.0, 20.0, 3.0, 6.0, 3.0]
    assert result.cap_reason[1:6] == ["s_max", "s_max", None, None, None]
    for model, true in SYNTHETIC.items():
        r, hi = result.radius[model], result.bracket_high[model]
        end = np.minimum(true, result.cap)
        inside = true <= result.cap          # found by bisection: lo < R <= hi, to tol
        assert np.all((r[inside] < true[inside]) & (true[inside] <= hi[inside]))
        assert np.all(hi[inside] - r[inside] <= tol + 1e-12)
        # Converging up to the search's end: the end itself, and a ray capped or limited.
        np.testing.assert_array_equal(r[~inside], end[~inside])
        assert result.capped[model].tolist() == (~inside).tolist()
    assert result.capped_rays("mujoco") == [1] and result.capped_rays("redundant") == []
    limited = {0: "near_singular", 6: "near_singular"}
    assert result.limited_rays("mujoco") == limited == result.limited_rays("redundant")
    assert result.area_is_lower_bound("mujoco") and not result.area_is_lower_bound("redundant")
    d = result.as_json()
    assert d["models"]["mujoco"]["capped_rays"] == [1]
    assert d["models"]["mujoco"]["limited_rays"] == {"0": "near_singular", "6": "near_singular"}
    assert d["area_is_lower_bound"] and d["s_max"] == 20.0 and d["first_reach"] == 3.0


def test_a_ray_that_fails_in_the_first_bracket_costs_what_it_did(widened):
    """Runs per model and ray (the probe at the bracket's end, the bisection, the three
    segment checks): a ray failing within (0, 3] costs 1 + ceil(log2(3 / 0.05)) = 7 + 3,
    as before the widening; one widened to s_max and failing there 4 probes (3, 6, 12, 20)
    + ceil(log2(8 / 0.05)) = 8 + 3; one converging up to its limit 2 probes + 3."""
    result, asked = widened
    per_ray = np.zeros(8, dtype=int)
    for model, ray, _ in asked:
        per_ray[ray] += model == "mujoco"
    assert per_ray.tolist() == [5, 7, 15, 10, 11, 10, 5, 10]
    assert result.evaluations == len(asked) == 152


def test_a_capped_region_is_a_lower_bound_in_every_headline(widened):
    result, _ = widened
    doc = roa_doc(result)
    note = roa_bound_note(doc)
    assert "mujoco at least" in note and "(1 of 8 rays capped)" in note
    assert "redundant" not in note
    assert f"**{note}**" in roa_header(doc)                 # roa.md and report.md
    rows = {line.split(" | ")[0][2:]: line.split(" | ") for line in roa_table(doc)[2:]}
    assert rows["mujoco"][1] == f"at least {result.area('mujoco'):.4g}"
    assert rows["mujoco"][2:4] == ["1", "2 (near_singular 2)"]
    assert rows["redundant"][1] == f"{result.area('redundant'):.4g}"
    # A document of an earlier release (none of the new keys) still renders, as before.
    old = copy.deepcopy(doc)
    for key in ("s_max", "first_reach", "cap_reason", "scan_spacing", "area_is_lower_bound"):
        del old[key]
    for d in old["models"].values():
        for key in ("capped_rays", "limited_rays", "area_is_lower_bound"):
            del d[key]
    assert roa_bound_note(old) is None and "at least" not in roa_header(old)
    assert "at least" not in "".join(roa_table(old))


@pytest.mark.parametrize("name", ["fivebar", "a_five_bar_of_a_much_longer_name_" * 3])
def test_the_figure_title_is_complete_and_inside_the_figure(widened, name):
    """roa.png's title (issue: clipped to "vebar: region of ..."), for the mechanism's
    name and for a name of about 100 characters: the whole text, every line of it within
    the figure, and the legend too."""
    result, _ = widened
    if name != "fivebar":                   # the same study under a longer name
        m = copy.copy(FIVEBAR)
        object.__setattr__(m, "name", name)
        vc = copy.copy(result.config.validate)
        object.__setattr__(vc, "mechanism", m)
        config = copy.copy(result.config)
        object.__setattr__(config, "validate", vc)
        result = copy.copy(result)
        result.config = config
    fig = _figure(result)
    try:
        fig.canvas.draw()
        title = fig._suptitle
        text = " ".join(title.get_text().split())
        assert text.startswith(f"{name}: region of attraction along 8 rays"), text
        assert text.endswith("; capped: 1 ray still converges at s = 20, the areas are "
                             "lower bounds"), text
        box, frame = title.get_window_extent(), fig.bbox
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and box.y1 <= frame.y1, (box, frame)
        legend = fig.axes[0].get_legend().get_window_extent()
        assert legend.x1 <= frame.x1 and legend.y0 >= frame.y0, (legend, frame)
    finally:
        import matplotlib.pyplot as plt
        plt.close(fig)


def test_the_five_bar_search_reaches_its_boundary_beyond_the_old_limit():
    """The five-bar on 4 rays (MuJoCo and the redundant model, tolerance 0.25): along
    theta4 (ray 1) and -theta1 (ray 2) the closed loop converges far beyond the old
    default s = 3 (the 32-ray default study, at tolerance 0.02, brackets the boundary in
    [9.574, 9.586]); along theta1 and -theta4 it fails just inside the near-singular
    start at s = 3.831 (bracket [3.701, 3.714] there). No ray is capped."""
    vc = SweepConfig(mechanism=FIVEBAR, params=FIVEBAR.preset(), params_label="default",
                     models=("mujoco", "redundant"))
    result = run_roa(RoaConfig(vc, plane=("theta1", "theta4"), rays=4, tolerance=0.25))
    for model in ("mujoco", "redundant"):
        r, hi = result.radius[model], result.bracket_high[model]
        assert np.all(hi - r <= 0.25)
        # Both brackets hold the boundary: they overlap the fine study's.
        assert np.all(r[[1, 2]] < 9.586) and np.all(hi[[1, 2]] >= 9.574), (r, hi)
        assert np.all(r[[0, 3]] < 3.714) and np.all(hi[[0, 3]] >= 3.701), (r, hi)
        assert not result.capped_rays(model) and not result.area_is_lower_bound(model)
    assert [result.cap_reason[k] for k in (0, 3)] == ["near_singular"] * 2
    np.testing.assert_array_equal(result.radius["mujoco"], result.radius["redundant"])


# ----------------------------------------------------------------------------- validate at the boundary
#: Three initial states (r, theta, r_dot, theta_dot, i) of the default validate sweep
#: (128 Sobol cases, seed 0: cases 40, 120 and 88) near the chute's far end, where
#: MuJoCo and the exact models lose the ball and the linearized-constraint model
#: holds it (observed failures at 0.57-0.81 s).
AT_THE_BOUNDARY = np.array([   # written as (r, r_dot, theta, theta_dot, i), reordered below
    [0.391753983994741, 0.03906066411836073, -0.3778109785169364, 2.5552682280540466,
     0.027891778873325307],
    [0.4025271805266337, 0.03316924980515615, 0.5862516425549982, 1.9219070672988892,
     -0.009298681912898094],
    [0.3991185129579948, 0.015715402921196074, -0.3609296802431346, -1.3347095996141434,
     -0.08755493953633217]])[:, [0, 2, 1, 3, 4]]


def test_default_region_reaches_where_the_stand_loses_the_ball():
    """The default region holds cases that fail
    on MuJoCo; MuJoCo and the redundant model agree up to the failure (consistent, by
    the same allowance), the linearized model does not fail there."""
    vc = _config(ics=AT_THE_BOUNDARY, ics_label="test", duration=1.0,
                 models=("mujoco", "redundant", "linearized"))
    q0, v0, x0 = vc.nominal
    n = STAND.n_independent
    dev = AT_THE_BOUNDARY - np.concatenate([q0[:n], v0[:n], x0])
    names = list(STAND.independent_names)
    for axis in vc.region:                  # the region's axes, by name
        d = dev[:, names.index(axis.name)]
        assert np.all((d >= -axis.low) & (d <= axis.half_width)), axis
    res = run_validation(vc)
    mj, red = res.outcomes["mujoco"], res.outcomes["redundant"]
    assert list(mj.outcome) == ["left_beam"] * 3 == list(red.outcome)
    # MuJoCo checks the chute once per 5 ms sample, the reduced model once per 1 ms
    # control period: the two failure times agree within a sample period.
    assert np.all(np.abs(mj.failed_at - red.failed_at) <= 5e-3 + 1e-12)
    pr = res.pairs["mujoco~redundant"]
    assert list(pr.verdict) == ["consistent"] * 3
    theta = pr.variables["theta"]
    # Compared before the failure only: the largest theta discrepancy lies before it,
    # and is of MuJoCo's numerical error (observed 1.5e-7..3.8e-7 rad), far below the
    # frozen states' difference after it (observed 1e-2 rad when compared there).
    assert np.all(theta.t_max < mj.failed_at)
    assert np.all(theta.max <= theta.allowance) and theta.max.max() < 1e-6
    assert np.all(theta.extrap_max <= 1e-6)
    lin = res.pairs["mujoco~linearized"]
    assert list(res.outcomes["linearized"].outcome) != ["left_beam"] * 3
    assert np.all((lin.verdict == "left_beam") == (lin.failed_side == "a"))
    assert (lin.failed_side == "a").sum() >= 1


def test_a_failed_pair_is_compared_up_to_its_first_failure():
    """Synthetic: after the failure each side is frozen at a different state; only the
    samples before it count. A difference before it is `differs`; a failure by the
    first sample leaves nothing to compare (`same_failure`)."""
    floor = STAND.defaults.compared["theta"]
    t = np.arange(5) * 0.1
    za = np.zeros((3, 5, 7))
    zb = np.zeros((3, 5, 7))
    za[:, 3:, 1], zb[:, 3:, 1] = 1.0, -1.0           # frozen apart after the failure
    zb[1, 1, 1] = 10 * floor                          # case 1 differs before it
    err = np.zeros_like(za)
    running = t[None, :] < np.array([0.25, 0.25, 0.05])[:, None]
    left = np.array(["left_beam"] * 3, dtype=object)

    def compare(at_a, at_b, undecided=None):
        return compare_pair(za, zb, err, err, columns={"theta": 1}, floors={"theta": floor},
                            t=t, fs=3.0, running=running, fail_a=left, fail_b=left,
                            failed_at_a=np.array(at_a), failed_at_b=np.array(at_b),
                            undecided=undecided)
    out = compare([0.3, 0.3, 0.1], [0.3, 0.3, 0.1])
    assert list(out.verdict) == ["consistent", "differs", "same_failure"]
    theta = out.variables["theta"]
    assert theta.max[0] == 0.0 and theta.max[1] == 10 * floor
    # The same failure more than a sample period (0.1 s here) apart differs, however
    # well the trajectories agree before the first of them.
    out = compare([0.3, 0.3, 0.1], [0.41, 0.3, 0.3])
    assert list(out.verdict) == ["differs", "differs", "differs"]
    # A case whose timestep levels disagree on failing is never consistent.
    out = compare([0.3, 0.3, 0.1], [0.3, 0.3, 0.1], undecided=np.array([True, False, True]))
    assert list(out.verdict) == ["differs", "differs", "differs"]
