"""The cut judges the program (FK of the leg lengths), not the intended path: paper cap case."""
import math

import numpy as np
import pytest

from psk_verify.io.case import load_case
from psk_verify.cut.unions import mesh_precision_mm
from psk_verify.cut.simulate import simulate_cut
from psk_verify.cut.deviation import gouge_attribution
from psk_verify.kinematics.hexapod import forward_kinematics, leg_jacobian
from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.verify import verify

from .helpers.cut_paths import faceted_ridge_rise

CASE = "cases/paper-ellipsoid-cap.toml"


@pytest.fixture(scope="module")
def cap():
    case = load_case(CASE)
    return case, verify(case)


def _motion_from_lengths(case, res, lengths):
    m = case.machine
    fk = forward_kinematics(m, lengths, res.fk.platform2machine, res.fk.platform_origin, case.tolerances)
    assert fk.converged.all()
    R, p = fk.platform2machine, fk.platform_origin
    axis = R[:, :, 2]
    cl = p - m.ell * axis
    off = res.plan.offsets
    steps = PoseSamples(R, p, off, cl, cl - case.workpiece_origin - off, axis)
    return Motion(steps, m.ell, case.workpiece_origin)


def test_leg_length_error_shows_as_predicted_normal_deviation_and_gouge(cap):
    case, res = cap
    surf, tol, Rb = case.surface, case.tolerances, case.tool.radius
    base = _motion_from_lengths(case, res, res.program_lengths)
    d_base, _, n_base = surf.surface_signed_distance(base.steps.cl_workpiece)
    assert np.allclose(d_base, Rb, atol=1e-6)  # the program as written reproduces the path
    S = np.arange(500, 510)
    g0, depth0 = gouge_attribution(base, surf, Rb, tol.gouge_mm)
    assert not g0.any()
    sag = depth0[S[0]:S[-1] + 2].max()  # the chord dip of these moves, as programmed
    assert 0 < sag < 0.002
    J = leg_jacobian(case.machine, res.fk.platform2machine[S], res.poses.legs[S], scaled=False)
    t = res.fk.platform2machine[S][:, :, 2]
    seen = []
    for leg in range(6):
        L = res.program_lengths.copy()
        L[S, leg] += 0.2
        # prediction, before cutting: [dp; dw] = J^-1 dL; dCL = dp - ell (dw x t); along the normal
        dq = np.linalg.solve(J, np.tile(np.eye(6)[leg] * 0.2, (len(S), 1))[..., None])[..., 0]
        dcl = dq[:, :3] - case.machine.ell * np.cross(dq[:, 3:], t)
        along_n = np.einsum("ij,ij->i", dcl, n_base[S])
        # the exact distance of the linearly displaced CL (the ball also slides along the curved
        # surface: that second-order part is |dCL_t|^2 / (2 rho), ~1e-3 mm here)
        d_pred, _, _ = surf.surface_signed_distance(base.steps.cl_workpiece[S] + dcl)
        pred = d_pred - Rb
        assert np.all(np.abs(pred - along_n) <= np.sum(dcl**2, axis=1) / (2 * 25.0))
        mo = _motion_from_lengths(case, res, L)
        d, _, _ = surf.surface_signed_distance(mo.steps.cl_workpiece)
        meas = d[S] - Rb
        assert np.allclose(meas, pred, atol=2e-4), (leg, meas - pred)  # FK vs its linearization: second order, ~1e-4
        assert np.allclose(d[np.setdiff1d(np.arange(len(d)), S)], Rb, atol=1e-6)
        g, depth = gouge_attribution(mo, surf, Rb, tol.gouge_mm)
        if pred.max() < -tol.gouge_mm - 2e-3:  # clearly a gouge at every perturbed step
            want = np.zeros(len(d), bool)
            want[S[0]:S[-1] + 2] = True  # the perturbed steps and the move out of the last one
            assert np.array_equal(g, want), (leg, np.nonzero(g)[0])
            # the move into S[k] is deepest at its deeper end, plus at most the chord sag the
            # unperturbed program already has between two CLs on the convex cap
            ends = np.maximum(-pred, np.r_[0.0, -pred[:-1]])
            assert np.all(depth[S] >= ends - 2e-4) and np.all(depth[S] <= ends + sag + 2e-4), (depth[S] - ends, sag)
        elif pred.min() > -tol.gouge_mm + 2e-3:
            assert not g[S].any()
        seen.append(np.abs(along_n).max())
    # the figure: up to 0.064 mm along the normal depending on the leg
    assert 0.02 < min(seen) and 0.06 < max(seen) < 0.07, seen
    # steps 500-509 lie in the machine's mirror plane y = 0 (pose and tool axis): the mirror legs
    # (1, 2), (3, 6), (4, 5) must show the same deviation
    assert np.abs(res.cl_machine[S, 1]).max() < 1e-9 and np.abs(res.axis[S, 1]).max() < 1e-9
    assert np.allclose(seen[0], seen[1]) and np.allclose(seen[2], seen[5]) and np.allclose(seen[3], seen[4])


@pytest.mark.slow
def test_cap_case_cut_has_no_gouge_and_scallop_within_its_curvature_bound(cap):
    case, res = cap
    mo = res.motion()
    cut = simulate_cut(mo, case.surface, case.tool, case.stock, case.tolerances)
    assert not cut.gouge.any() and not cut.shank_stock.any() and not cut.holder_stock.any()
    assert cut.max_gouge_mm <= case.tolerances.gouge_mm
    assert cut.methods_agree, (cut.agreement_mm, cut.agreement_bound_mm)
    # step-over 1 mm in plan on a cap whose normal is within 12 deg of +z: on the surface the
    # step-over is at most 1/cos(12 deg); with the cusp w^2/2 (1/R + 1/rho_min), w = s/2,
    # rho_min = a^2/c = 31.25 mm plus the 0.5 mm feed spacing's own cusp (R - sqrt(R^2 - 0.0625))
    # and the lead angle making the effective radius no smaller than R.
    s = 1.0 / np.cos(np.radians(12.0))
    R = case.tool.radius
    bound = (s / 2) ** 2 / 2 * (1 / R + 1 / 31.25) + (R - np.sqrt(R * R - 0.25**2))
    assert cut.zmap.scallop_max_mm <= bound + cut.zmap.error_bound_mm
    # the manifold's ridge lies up to faceted_ridge_rise (more than the chord error) above the truth
    rise = faceted_ridge_rise(cut.chord_error_mm, s / 2, R)
    prec = mesh_precision_mm(cut.machined, booleans=math.ceil(math.log2(len(mo.steps.cl_workpiece))) + 1, roundings=3)
    assert cut.manifold.scallop_max_mm <= bound + rise + prec + cut.zmap.error_bound_mm
    assert cut.machined.genus() == 0


@pytest.mark.slow
def test_cl_file_too_deep_gives_gouge_in_the_program_at_exactly_those_steps(tmp_path):
    from psk_verify.geometry.toolpath import Toolpath
    from psk_verify.io.cl import write_cl_file
    from psk_verify.verify import load_toolpath

    case = load_case(CASE)
    tp = load_toolpath(case)
    cl = np.array(tp.cl)
    deep = np.arange(500, 505)
    cl[deep] -= 0.3 * np.asarray(tp.normal)[deep]  # 0.3 mm into the part along the normal
    path = tmp_path / "deep.csv"
    write_cl_file(path, Toolpath(cl=cl, axis=np.array(tp.axis), pass_index=np.zeros(len(cl), int), source=str(path)))
    res = verify(case, toolpath_override=path, checks=("cut",))
    gouged = np.array(["gouge" in res.reasons.step(i) for i in range(res.steps)])
    assert np.nonzero(gouged)[0].tolist() == list(range(500, 506))  # and the move out of the last one
    assert res.cut.gouge_depth_mm[deep] == pytest.approx(0.3, abs=2e-3)
    assert 0.3 - res.cut.chord_error_mm - 2e-3 <= res.cut.max_gouge_mm <= 0.3 + 2e-3
    assert res.verdict == "fail"
