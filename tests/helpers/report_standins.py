"""Small synthetic stand-ins for the collision scene and the cut, for the report tests.

They carry the fields the report reads (``psk_verify.report.model`` uses ``getattr``
and tolerates their absence), with values whose right answers the tests know:

* the scene's distances are built from the capsule leg clearances and a known
  spindle-part distance; its exporter places simple trimesh bodies at the pose of
  each step (boxes, cylinders) straight from the kinematic core's arrays;
* the cut's machined surface is the design surface moved along its own normal by
  a known ``delta(u, v)``, so the exact deviation of every vertex is ``delta``;
  its deviation samples hold a known number of gouges and excesses.
"""
from __future__ import annotations

import dataclasses
import math
import time
from types import SimpleNamespace

import numpy as np
import trimesh

SCENE_PAIRS = ("leg1-leg2", "spindle-part", "holder-stock", "ball-part")


def _T(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def scene_exporter(result):
    """``f(step) -> trimesh.Scene``: base, platform, spindle, legs, table, part at that step."""
    m = result.case.machine
    wo = np.asarray(result.case.workpiece_origin, float)

    def export(step: int) -> trimesh.Scene:
        R = np.asarray(result.poses.platform2machine[step])
        p = np.asarray(result.poses.platform_origin[step])
        off = np.asarray(result.plan.offsets[step])
        sc = trimesh.Scene()
        base = trimesh.creation.cylinder(radius=320.0, height=20.0, sections=24)
        base.apply_translation(m.base_origin + [0, 0, 10.0])
        sc.add_geometry(base, geom_name="base", node_name="base_0")
        plat = trimesh.creation.cylinder(radius=210.0, height=10.0, sections=24)
        plat.apply_transform(_T(R, p))
        sc.add_geometry(plat, geom_name="platform", node_name="platform_0")
        spindle = trimesh.creation.box(extents=(60.0, 60.0, 100.0))
        spindle.apply_transform(_T(R, p + R @ np.array([0.0, 0.0, -60.0])))
        spindle.visual.face_colors = [200, 140, 60, 255]
        sc.add_geometry(spindle, geom_name="spindle", node_name="spindle_0")
        A = np.asarray(result.poses.platform_joints[step])
        for j in range(6):
            leg = trimesh.creation.cylinder(radius=m.leg_diameter / 2, segment=np.stack([m.base_joints[j], A[j]]), sections=8)
            sc.add_geometry(leg, geom_name=f"leg{j + 1}", node_name=f"leg{j + 1}_0")
        table = trimesh.creation.box(extents=(300.0, 300.0, 20.0))
        table.apply_translation(wo + off + [0, 0, -10.0])
        sc.add_geometry(table, geom_name="table", node_name="table_0")
        part = trimesh.creation.box(extents=(50.0, 100.0, 20.0))
        part.apply_translation(wo + off + [0, 0, 10.0])
        sc.add_geometry(part, geom_name="part", node_name="part_0")
        return sc

    return export


def with_scene(result, collide_steps=(3, 4)):
    """``result`` with a scene stand-in; ``collide_steps`` get ``collision:spindle-part``."""
    n = result.steps
    cap = np.asarray(result.legs.capsule_clearance)
    dist = np.empty((n, len(SCENE_PAIRS)))
    dist[:, 0] = cap[:, 0] + 0.5  # real shape >= capsule
    dist[:, 1] = 40.0 + np.arange(n) % 7  # spindle-part
    dist[:, 2] = 25.0
    dist[:, 3] = 2.0 + 0.1 * (np.arange(n) % 5)
    collide = np.zeros(n, bool)
    collide[list(collide_steps)] = True
    dist[collide, 1] = -1.25
    arg = dist.argmin(axis=1)
    scene = SimpleNamespace(
        pairs=SCENE_PAIRS,
        distance=dist,
        distances_at=lambda rows, pairs=None: dist[np.ix_(np.asarray(rows, int), [SCENE_PAIRS.index(p) for p in (pairs or SCENE_PAIRS)])],
        min_clearance=dist.min(axis=1),
        min_pair=tuple(SCENE_PAIRS[a] for a in arg),
        leg_leg=cap + 0.5,
        clearance=1.0,
        summary=lambda: {"collision_steps": int(collide.sum()), "checked_pairs": len(SCENE_PAIRS),
                         "timing": {"steps_s": time.perf_counter(), "fcl_calls": 3}},  # varies run to run
    )
    reasons = result.reasons.extend(["collision:spindle-part"], collide[:, None])
    return dataclasses.replace(result, scene=scene, reasons=reasons)


def machined_patch(surface, delta, nu: int = 40, nv: int = 40):
    """The design surface over a central patch, moved along its normal by ``delta(u, v)``."""
    u = np.linspace(math.pi / 4, 3 * math.pi / 4, nu)
    v = np.linspace(-25.0, 25.0, nv)
    U, V = np.meshgrid(u, v, indexing="ij")
    S, _, _ = surface.evaluate(U, V)
    n = surface.normal(U, V)
    d = delta(U, V)
    pts = (S + d[..., None] * n).reshape(-1, 3)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b, c, e = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, e], 1)])
    return pts, faces, d.reshape(-1)


def delta_uv(U, V):
    return 0.05 + 0.04 * np.sin(3 * U) * np.cos(V / 10.0)


def display_mesh_of(vertices, faces, machined=None):
    """A stand-in cut's ``display_mesh(surface, max_faces=, decimals=)``: the library's
    own decimation and exact distance (``CutResult.display_mesh`` calls the same
    :func:`psk_verify.geometry.decimate.display_mesh`) over this mesh; the tests check
    the deviations against the known ``delta``, not against this."""
    from psk_verify.geometry.decimate import display_mesh

    made = np.ones(len(faces), bool) if machined is None else np.asarray(machined, bool)
    return lambda surface, *, max_faces, decimals: display_mesh(vertices, faces, made, surface, max_faces=max_faces, decimals=decimals)


def with_cut(result, n_gouge: int = 7, n_excess: int = 11, gouge_steps=(5,)):
    """``result`` with a cut stand-in (machined patch, samples, both methods' numbers)."""
    surf = result.case.surface
    pts, faces, d = machined_patch(surf, delta_uv)
    rng = np.random.default_rng(5)
    k = 500
    sample_pts = pts[rng.choice(len(pts), k, replace=False)]
    dev = rng.uniform(0.0, 0.2, k)
    dev[:n_gouge] = -0.05 - 0.01 * np.arange(n_gouge)
    dev[n_gouge:n_gouge + n_excess] = 0.6 + 0.01 * np.arange(n_excess)
    n = result.steps
    gouge = np.zeros(n, bool)
    gouge[list(gouge_steps)] = True
    depth = np.where(gouge, 0.04, -0.3)

    def meth(name, g, e):
        return SimpleNamespace(method=name, max_gouge_mm=g, max_excess_mm=e, scallop_max_mm=0.07, scallop_mean_mm=0.03, removed_volume_mm3=1234.5, samples=k, error_bound_mm=0.02)

    cut = SimpleNamespace(
        machined_trimesh=lambda: trimesh.Trimesh(pts, faces, process=False),
        display_mesh=display_mesh_of(pts, faces),
        deviation_points=sample_pts,
        deviation_mm=dev,
        manifold=meth("manifold", 0.11, 0.7),
        zmap=meth("zmap", 0.1, 0.69),
        max_gouge_mm=0.11,
        max_excess_mm=0.7,
        scallop_max_mm=0.07,
        scallop_mean_mm=0.03,
        removed_volume_mm3=1234.5,
        chord_error_mm=0.02,
        agreement_mm=0.01,
        agreement_bound_mm=0.04,
        methods_agree=True,
        part_failures=("excess",),
        gouge=gouge,
        gouge_depth_mm=depth,
        summary=lambda: {"max_gouge_mm": 0.11},
    )
    reasons = result.reasons.extend(["gouge"], gouge[:, None])
    return dataclasses.replace(result, cut=cut, reasons=reasons, part_failures={"excess": 1}), d
