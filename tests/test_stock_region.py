"""The in-process stock built only where the cut can reach equals the whole-part stock there.

Independent reference: the whole part's Minkowski sum (``stock_manifold`` without a region)
intersected with the same box afterwards; the region form clips the design solid first."""
import math

import manifold3d as m3d
import numpy as np
import pytest

from psk_verify.cut.stock import Stock, stock_manifold
from psk_verify.cut.pieces import ball_path
from psk_verify.cut.simulate import cut_region, start_sweep
from psk_verify.cut.unions import finish_manifold_cut
from psk_verify.geometry.surface import Ellipsoid
from psk_verify.tolerances import Tolerances
from psk_verify.geometry.tool import Tool

from .helpers.cut_paths import motion_from_cl, surface_raster

E = Ellipsoid((25.0, 50.0, 20.0))


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(list(hi - lo)).translate(list(lo))


@pytest.mark.parametrize("allowance", [0.3, 1.5])
@pytest.mark.parametrize("lo, hi", [
    ([-8.0, -16.0, -2.0], [8.0, 16.0, 22.0]),  # the crown
    ([15.0, -5.0, -2.0], [30.0, 5.0, 25.0]),  # over the rim at x = a: the allowance's ring outside the design
    ([-40.0, -60.0, -5.0], [40.0, 60.0, 30.0]),  # holds the whole part
    ([2.0, 3.0, 5.0], [4.0, 7.0, 30.0]),  # a small column cut off below
])
def test_region_stock_is_the_whole_stock_inside_the_box(allowance, lo, hi):
    stock = Stock(allowance=allowance)
    whole = stock_manifold(stock, E, 0.02)
    ref = whole ^ _box(lo, hi)
    got = stock_manifold(stock, E, 0.02, region=(np.array(lo), np.array(hi)))
    assert got.status() == m3d.Error.NoError
    assert got.volume() == pytest.approx(ref.volume(), rel=1e-9, abs=1e-9)
    # the same solid, not only the same volume (float32 vertices: rounding-level slivers only)
    assert (ref - got).volume() < 1e-6 and (got - ref).volume() < 1e-6
    if hi[0] - lo[0] < 50:  # a real part of the part: smaller than the whole
        assert ref.volume() < whole.volume()


def test_region_of_a_box_stock_is_the_box_intersection():
    stock = Stock(box=np.array([[-5.0, -5.0, -3.0], [5.0, 5.0, 1.0]]))
    got = stock_manifold(stock, E, 0.02, region=(np.array([0.0, -10, -10]), np.array([2.0, 10, 10])))
    assert got.volume() == pytest.approx(2.0 * 10.0 * 4.0, rel=1e-12)
    empty = stock_manifold(stock, E, 0.02, region=(np.array([6.0, -10, -10]), np.array([8.0, 10, 10])))
    assert empty.is_empty()


@pytest.mark.parametrize("stock", [Stock(allowance=0.3), Stock(box=np.array([[-30.0, -55.0, 0.0], [30.0, 55.0, 26.0]]))])
def test_cut_of_the_region_stock_removes_what_the_whole_stock_loses(stock):
    """Tilted tool, buried (the flutes reach sideways, up to R + flute_length from the ball path):
    the region holds everything the unions remove."""
    tool = Tool(radius=2.5)
    tol = Tolerances()
    cl = surface_raster(E, np.arange(-4.0, 4.01, 0.5), np.arange(-2.0, 2.01, 1.0), lambda k: 1.0)  # buried: the flutes cut
    tilt = math.radians(25.0)
    axes = np.tile([math.sin(tilt), 0.0, math.cos(tilt)], (len(cl), 1))
    motion = motion_from_cl(cl, axes)
    path_pts, path_axes, _ = ball_path(motion, 0.25 * tol.chord_mm)
    region = cut_region(path_pts, tool, E, stock)
    out = []
    for reg in (None, region):
        job, plan = start_sweep(path_pts, path_axes, E, tool, stock, tol, workers=1)
        assert plan.flute_hulls > 0  # the flutes do cut here: their reach is what the region must hold
        mc = finish_manifold_cut(stock_manifold(stock, E, tol.chord_mm, region=reg), job)
        out.append(mc)
    whole, part = out
    removed_whole = whole.volume_before - whole.volume_after
    removed_part = part.volume_before - part.volume_after
    assert removed_whole > 1.0
    assert removed_part == pytest.approx(removed_whole, rel=1e-7)
    # inside the region the machined parts are the same solid
    box = _box(*region)
    assert ((whole.manifold ^ box) - part.manifold).volume() < 1e-5
    assert (part.manifold - (whole.manifold ^ box)).volume() < 1e-5
