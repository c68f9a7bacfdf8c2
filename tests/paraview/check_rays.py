"""pvpython check of the ray series (`output.rays = true`): `fields/rays.xdmf`.

usage: pvpython check_rays.py RAYS.xdmf COUNTS

COUNTS is a comma-separated list of the ray counts of every step of the series, in time
order, as the HDF5 files hold them (the test reads them with h5dump). For every step the
script opens the series with ParaView's XDMF Reader at that time and checks that the block
`rays` has exactly that many points; where there are rays, that the arrays `energy_J`
(positive, finite), `direction` (3 components, unit length to 1e-9), `reflections`, `level` and
`index` are there. Steps with no ray in flight must load as an empty cloud, not fail.
Exit 0 on success, 1 with a `check_rays: FAIL:` line otherwise, 2 on bad usage.
"""

import math
import os
import sys


def fail(msg):
    sys.stderr.write("check_rays: FAIL: %s\n" % msg)
    sys.stderr.flush()
    sys.exit(1)


if len(sys.argv) != 3:
    sys.stderr.write("usage: pvpython check_rays.py RAYS.xdmf COUNTS\n")
    sys.exit(2)
XDMF = sys.argv[1]
try:
    COUNTS = [int(c) for c in sys.argv[2].split(",")]
except ValueError as e:
    sys.stderr.write("check_rays: bad COUNTS: %s\n" % e)
    sys.exit(2)
if not os.path.isfile(XDMF):
    sys.stderr.write("check_rays: %s: no such file\n" % XDMF)
    sys.exit(2)

from paraview import servermanager as sm  # noqa: E402
from paraview.simple import XDMFReader  # noqa: E402
from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from blocks import leaves  # noqa: E402



reader = XDMFReader(FileNames=[XDMF])
times = list(reader.TimestepValues) if reader.TimestepValues else []
if len(times) != len(COUNTS):
    fail("%d time steps in the series, %d expected" % (len(times), len(COUNTS)))
for t, n in zip(times, COUNTS):
    reader.UpdatePipeline(t)
    blocks = [(nm, ds) for nm, ds in leaves(sm.Fetch(reader)) if (nm or "").startswith("rays")]
    got = sum(ds.GetNumberOfPoints() for _, ds in blocks)
    if got != n:
        fail("t = %g: %d rays read, %d in the file" % (t, got, n))
    if n == 0:
        continue
    for _, ds in blocks:
        pd = ds.GetPointData()
        names = [pd.GetArrayName(i) for i in range(pd.GetNumberOfArrays())]
        for a in ("energy_J", "direction", "reflections", "level", "index"):
            if pd.GetArray(a) is None:
                fail("t = %g: no array %s (arrays: %s)" % (t, a, names))
        e = vtk_to_numpy(pd.GetArray("energy_J"))
        if not (np.all(np.isfinite(e)) and np.all(e > 0)):
            fail("t = %g: energy_J not positive and finite: %s" % (t, e[:5]))
        d = vtk_to_numpy(pd.GetArray("direction"))
        if d.shape != (n, 3) or np.max(np.abs(np.linalg.norm(d, axis=1) - 1.0)) > 1e-9:
            fail("t = %g: directions not unit 3-vectors (shape %s)" % (t, d.shape))
print("check_rays: ok, %d steps, ray counts %s" % (len(times), COUNTS))
