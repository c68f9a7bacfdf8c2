"""ParaView check of meltpoint's field output (issue #7).

Usage (ParaView 5.11 from Debian; it needs an X display, so run it under Xvfb):

    xvfb-run -a pvpython tests/paraview/check_fields.py FIELD.xdmf OUT.png EXPECTED_MAX_K [RTOL]

It opens the XDMF series FIELD.xdmf written by `meltpoint run` (fields/field.xdmf) the way a
user does, in ParaView, and checks:

- the series has at least one time step;
- both point clouds, `nodes` and `points`, are there, each with a point array `temperature`;
- at every time step, every temperature is finite and inside [1, 1e5] K;
- at the last time step, the largest nodal temperature equals EXPECTED_MAX_K to RTOL (relative,
  default 1e-6), and no material-point temperature exceeds the nodal range (LME weights are
  positive and sum to one, so an interpolated value lies between the nodal extremes);
- the "Xdmf3 Reader" (Xdmf3ReaderT, the one io/README.md names) reads the same point counts and
  the same last-step maximum;

then renders both clouds of the last step as points coloured by temperature into OUT.png
(1000x700, white background, colour bar) and checks that the picture is not a single flat
colour. Any failed check prints
`check_fields: FAIL: <what>` on stderr and exits with status 1 (2 for bad arguments).

Which reader. ParaView 5.11 has three XDMF readers; on meltpoint's files (a Temporal collection
of Spatial collections, one `Uniform` grid per cloud with `Polyvertex` topology and no
connectivity DataItem):

- `XDMFReader` (the XDMF 2 reader, "XDMF Reader" in the GUI) gives a multiblock with the blocks
  `nodes` and `points` and one vertex cell per point, so every representation (Surface, Points,
  Point Gaussian) draws it. This script reads and renders with it.
- `Xdmf3ReaderT` ("Xdmf3 Reader") names the blocks too and reads the same arrays, but builds
  *no cells* from that Polyvertex topology (0 cells), so the default Surface and the Points
  representations draw nothing; only Point Gaussian shows the cloud. It is used here as a
  cross-check of the data only.
- `Xdmf3ReaderS` ("Xdmf3 Reader (Top Level Partition)") merges the two grids of a step into
  one unnamed vtkMultiPieceDataSet (nodes and points cannot be told apart) and also has no
  cells; it is not used.

Offscreen: Debian's ParaView is built against X (GLX), not EGL/OSMesa: `pvpython
--force-offscreen-rendering` without a display crashes with SIGSEGV in XSync, so the script is
run under `xvfb-run -a`.
"""

import math
import os
import re
import sys
import traceback


def fail(msg):
    sys.stderr.write("check_fields: FAIL: %s\n" % msg)
    sys.stderr.flush()
    sys.exit(1)


def usage(msg):
    sys.stderr.write("check_fields: %s\nusage: pvpython check_fields.py FIELD.xdmf OUT.png "
                     "EXPECTED_MAX_K [RTOL]\n" % msg)
    sys.exit(2)


if len(sys.argv) not in (4, 5):
    usage("expected 3 or 4 arguments, got %d" % (len(sys.argv) - 1))
XDMF, PNG = sys.argv[1], sys.argv[2]
try:
    EXPECTED = float(sys.argv[3])
    RTOL = float(sys.argv[4]) if len(sys.argv) == 5 else 1e-6
except ValueError as e:
    usage("bad number: %s" % e)
if not (math.isfinite(EXPECTED) and EXPECTED > 0 and RTOL > 0):
    usage("EXPECTED_MAX_K must be a positive finite number and RTOL positive")

if not os.path.isfile(XDMF):
    usage("%s: no such file" % XDMF)

T_LO, T_HI = 1.0, 1e5

from paraview import servermanager as sm  # noqa: E402
from paraview.simple import (  # noqa: E402
    ColorBy, CreateRenderView, GetColorTransferFunction, GetScalarBar, Render, SaveScreenshot, Show,
    XDMFReader, Xdmf3ReaderT)
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
from vtkmodules.vtkIOImage import vtkPNGReader  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from blocks import leaves  # noqa: E402



def clouds(reader, t, what):
    """{'nodes': dataset, 'points': dataset} of `reader` at time `t`."""
    reader.UpdatePipeline(t)
    data = sm.Fetch(reader)
    found = {}
    for name, ds in leaves(data):
        base = re.sub(r"\[\d+\]$", "", name or "")
        if base in ("nodes", "points"):
            if base in found:
                fail("%s: two blocks named %s at t = %g" % (what, base, t))
            found[base] = ds
    for base in ("nodes", "points"):
        if base not in found:
            fail("%s: no block `%s` at t = %g (blocks: %s)"
                 % (what, base, t, [n for n, _ in leaves(data)]))
    return found


def temperature(ds, cloud, t, what):
    arr = ds.GetPointData().GetArray("temperature")
    if arr is None:
        names = [ds.GetPointData().GetArrayName(i) for i in range(ds.GetPointData().GetNumberOfArrays())]
        fail("%s: %s at t = %g has no point array `temperature` (arrays: %s)" % (what, cloud, t, names))
    v = vtk_to_numpy(arr).astype(np.float64)
    if v.size != ds.GetNumberOfPoints() or v.size == 0:
        fail("%s: %s temperature has %d values for %d points" % (what, cloud, v.size, ds.GetNumberOfPoints()))
    bad = ~np.isfinite(v)
    if bad.any():
        fail("%s: %s temperature at t = %g has %d non-finite values" % (what, cloud, t, int(bad.sum())))
    lo, hi = float(v.min()), float(v.max())
    if lo < T_LO or hi > T_HI:
        fail("%s: %s temperature range [%.6g, %.6g] K at t = %g is outside [%g, %g] K"
             % (what, cloud, lo, hi, t, T_LO, T_HI))
    return v


def main():
    # --- the data, through the XDMF reader ------------------------------------------------------
    reader = XDMFReader(FileNames=[XDMF])
    times = list(reader.TimestepValues) if reader.TimestepValues else []
    if not times:
        # A single-step file has no time list; ParaView reports it as one step at its time.
        times = [0.0]
    for t in times:
        c = clouds(reader, t, "XDMFReader")
        for cloud in ("nodes", "points"):
            temperature(c[cloud], cloud, t, "XDMFReader")
    last = times[-1]
    c = clouds(reader, last, "XDMFReader")
    tn = temperature(c["nodes"], "nodes", last, "XDMFReader")
    tp = temperature(c["points"], "points", last, "XDMFReader")
    n_nodes, n_points = c["nodes"].GetNumberOfPoints(), c["points"].GetNumberOfPoints()
    max_n = float(tn.max())
    rel = abs(max_n - EXPECTED) / abs(EXPECTED)
    if not rel <= RTOL:
        fail("last step (t = %r): max nodal temperature %.17g K, expected %.17g K (relative "
             "difference %.3g > %g)" % (last, max_n, EXPECTED, rel, RTOL))
    span = max(1.0, float(tn.max() - tn.min()))
    if tp.max() > tn.max() + 1e-9 * span or tp.min() < tn.min() - 1e-9 * span:
        fail("last step: material-point temperatures [%.9g, %.9g] K leave the nodal range "
             "[%.9g, %.9g] K" % (tp.min(), tp.max(), tn.min(), tn.max()))

    # --- cross-check with the Xdmf3 reader ------------------------------------------------------
    x3 = Xdmf3ReaderT(FileName=[XDMF])
    t3 = list(x3.TimestepValues) if x3.TimestepValues else [0.0]
    if len(t3) != len(times) or any(abs(a - b) > 1e-12 * max(1e-30, abs(b)) for a, b in zip(t3, times)):
        fail("Xdmf3ReaderT sees the time steps %s, XDMFReader %s" % (t3, times))
    c3 = clouds(x3, t3[-1], "Xdmf3ReaderT")
    if (c3["nodes"].GetNumberOfPoints(), c3["points"].GetNumberOfPoints()) != (n_nodes, n_points):
        fail("Xdmf3ReaderT reads %d nodes / %d points, XDMFReader %d / %d"
             % (c3["nodes"].GetNumberOfPoints(), c3["points"].GetNumberOfPoints(), n_nodes, n_points))
    tn3 = temperature(c3["nodes"], "nodes", t3[-1], "Xdmf3ReaderT")
    if float(tn3.max()) != max_n:
        fail("Xdmf3ReaderT last-step max %.17g K differs from XDMFReader's %.17g K" % (tn3.max(), max_n))
    x3_cells = c3["points"].GetNumberOfCells()

    # --- render both clouds of the last step ---------------------------------------------
    view = CreateRenderView()
    W, H = 1000, 700
    view.ViewSize = [W, H]
    view.ViewTime = last
    view.OrientationAxesVisibility = 1
    try:
        view.UseColorPaletteForBackground = 0
    except AttributeError:
        pass
    view.Background = [1.0, 1.0, 1.0]
    disp = Show(reader, view)
    disp.SetRepresentationType("Points")
    disp.PointSize = 7.0
    disp.RenderPointsAsSpheres = 1
    ColorBy(disp, ("POINTS", "temperature"))
    lut = GetColorTransferFunction("temperature")
    lut.ApplyPreset("Inferno (matplotlib)", True)
    lo, hi = float(min(tn.min(), tp.min())), float(max(tn.max(), tp.max()))
    lut.RescaleTransferFunction(lo, hi if hi > lo else lo + 1.0)
    disp.SetScalarBarVisibility(view, True)
    bar = GetScalarBar(lut, view)
    bar.Title = "temperature [K]"
    bar.ComponentTitle = ""
    bar.TitleColor = [0, 0, 0]
    bar.LabelColor = [0, 0, 0]
    view.CameraPosition = [1.0, -1.6, 1.2]
    view.CameraFocalPoint = [0.0, 0.0, 0.0]
    view.CameraViewUp = [0.0, 0.0, 1.0]
    view.ResetCamera()
    Render(view)
    SaveScreenshot(PNG, view, ImageResolution=[W, H])

    # --- the picture is not flat --------------------------------------------------------------------
    png = vtkPNGReader()
    if not png.CanReadFile(PNG):
        fail("%s was not written as a PNG" % PNG)
    png.SetFileName(PNG)
    png.Update()
    img = png.GetOutput()
    dims = img.GetDimensions()
    if (dims[0], dims[1]) != (W, H):
        fail("%s is %dx%d, expected %dx%d" % (PNG, dims[0], dims[1], W, H))
    px = vtk_to_numpy(img.GetPointData().GetScalars())[:, :3].astype(np.int64)
    key = (px[:, 0] << 16) | (px[:, 1] << 8) | px[:, 2]
    colours = np.unique(key).size
    white = int(np.count_nonzero(key == 0xFFFFFF))
    drawn = 1.0 - white / float(key.size)
    if colours < 20 or drawn < 0.02:
        fail("%s looks empty: %d distinct colours, %.2f%% of the pixels not background"
             % (PNG, colours, 100 * drawn))

    print("check_fields: OK: %d steps, last t = %r s, %d nodes, %d points, nodal T in [%.6g, %.6g] K, "
          "max %.12g K (expected %.12g K, rel. diff %.2g); Xdmf3ReaderT agrees (%d cells from Polyvertex); "
          "%s: %dx%d, %d colours, %.1f%% drawn"
          % (len(times), last, n_nodes, n_points, tn.min(), tn.max(), max_n, EXPECTED, rel, x3_cells,
             PNG, W, H, colours, 100 * drawn))
    sys.stdout.flush()


try:
    main()
except SystemExit:
    raise
except Exception:  # a ParaView/VTK error is a failed check, not a crash with status 0
    traceback.print_exc()
    fail("unexpected error: %s" % sys.exc_info()[1])
