"""Render the last fluid frame of a run offscreen to a PNG with ParaView (``pvpython``).

Shows the velocity magnitude |u| on the fluid (``fluid_fraction > 0``: the cells covered by the
solid are hidden) with the solid's deformed mesh (``displacement`` warp) in grey on top, at
the last time of ``RUN_DIR/fluid.pvd``.

Usage (ParaView 5.10 or later; ``pvpython`` is ParaView's Python, not the project's venv)::

    pvpython scripts/render_last_frame.py RUN_DIR [--out PNG] [--size 1600 1000]
    xvfb-run -a pvpython scripts/render_last_frame.py RUN_DIR      # no display (servers, CI)

or with an offscreen (EGL/OSMesa) ParaView build: ``pvbatch scripts/render_last_frame.py
RUN_DIR``. On Debian/Ubuntu: ``apt-get install paraview python3-paraview xvfb`` (ParaView 5.11,
with which this script was run). Under a heavy machine load Xvfb may not be up in time
("bad X server connection"): run the command again.

The PNG goes to ``RUN_DIR/last_frame.png`` unless ``--out`` is given. Runs with
``output.format = "xdmf"`` are read from ``fluid.xdmf``/``solid.xdmf`` instead (the Xdmf3
reader; VTX ``.bp`` files need ParaView's ADIOS2 reader and are not handled here).
"""

import argparse
import os
import sys

from paraview import simple as pv


def _reader(run_dir, stem):
    for ext, make in ((".pvd", pv.PVDReader), (".xdmf", pv.Xdmf3ReaderT)):
        path = os.path.join(run_dir, stem + ext)
        if os.path.exists(path):
            return make(FileName=path)
    return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", help="a run folder (with fluid.pvd or fluid.xdmf)")
    ap.add_argument("--out", help="PNG file (default RUN_DIR/last_frame.png)")
    ap.add_argument("--size", type=int, nargs=2, default=(1600, 1000), metavar=("W", "H"))
    a = ap.parse_args(argv)
    fluid = _reader(a.run_dir, "fluid")
    if fluid is None:
        sys.exit(f"no fluid.pvd or fluid.xdmf in {a.run_dir}")
    times = list(fluid.TimestepValues) if fluid.TimestepValues else [0.0]
    t_last = times[-1]
    view = pv.CreateView("RenderView")
    view.ViewSize = list(a.size)
    view.OrientationAxesVisibility = 0
    view.Background = [1.0, 1.0, 1.0]
    try:  # ParaView >= 5.10: a single background colour instead of the palette's
        view.UseColorPaletteForBackground = 0
    except AttributeError:
        pass
    view.ViewTime = t_last
    # fluid_fraction is cell data; the cells with fraction 0 lie inside the solid
    fl = pv.Threshold(Input=fluid, Scalars=["CELLS", "fluid_fraction"])
    try:  # ParaView >= 5.10
        fl.LowerThreshold, fl.UpperThreshold = 1e-12, 1.0
        fl.ThresholdMethod = "Between"
    except AttributeError:  # older: ThresholdRange
        fl.ThresholdRange = [1e-12, 1.0]
    speed = pv.Calculator(Input=fl, AttributeType="Point Data", ResultArrayName="speed",
                          Function="mag(u)")
    disp = pv.Show(speed, view)
    pv.ColorBy(disp, ("POINTS", "speed"))
    lut = pv.GetColorTransferFunction("speed")
    lut.ApplyPreset("Viridis (matplotlib)", True)
    disp.RescaleTransferFunctionToDataRange(False, True)
    disp.SetScalarBarVisibility(view, True)
    bar = pv.GetScalarBar(lut, view)
    bar.Title, bar.ComponentTitle = "|u| [m/s]", ""
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    solid = _reader(a.run_dir, "solid")
    if solid is not None:
        warped = pv.WarpByVector(Input=solid, Vectors=["POINTS", "displacement"])
        sd = pv.Show(warped, view)
        sd.ColorArrayName = ["POINTS", ""]  # solid colour, no array
        sd.AmbientColor = sd.DiffuseColor = [0.55, 0.55, 0.55]
        b = fluid.GetDataInformation().GetBounds()
        sd.Position = [0.0, 0.0, 0.05 * max(b[1] - b[0], b[3] - b[2])]  # above the fluid
    text = pv.Text(Text=f"t = {t_last:.4g} s")
    td = pv.Show(text, view)
    td.Color = [0.0, 0.0, 0.0]
    td.WindowLocation = "Upper Left Corner"
    view.InteractionMode = "2D"
    pv.ResetCamera(view)
    out = a.out or os.path.join(a.run_dir, "last_frame.png")
    pv.SaveScreenshot(out, view, ImageResolution=list(a.size))
    print(f"wrote {out} (t = {t_last:.6g} s, frame {len(times)} of {len(times)})")


if __name__ == "__main__":
    main()
