"""Side-by-side benchmark: VTK's vtkFixedPointVolumeRayCastMapper against voxray on BENCH.md scenes.

Both render the same data, image size, sample distance (half the shortest voxel edge, VTK's
auto-adjustment off), opacity ramp (per shortest voxel edge), colour, Phong material, light and
camera. Rounds alternate VTK frames and a `voxray bench` run, so machine noise hits both; the
script prints the median ms/frame of each side and the ratio, and saves VTK's and voxray's
image side by side. Both use every core unless --threads gives them the same smaller number.

Run it through bench/peers/run.sh, which makes the virtual environment.
"""

import argparse
import json
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import nibabel
import numpy as np
import vtk
from vtk.util import numpy_support

ROOT = Path(__file__).resolve().parents[2]

# BENCH.md: file, LTh, HTh, highOp.
SCENES = {
    "E-semi": ("opensciviz/engine.nii.gz", 40.0, 180.0, 0.2),
    "E-opaque": ("opensciviz/engine.nii.gz", 100.0, 110.0, 0.95),
    "A-semi": ("ct/CT_AVM.nii.gz", 60.0, 300.0, 0.15),
    "A-opaque": ("ct/CT_AVM.nii.gz", 150.0, 160.0, 0.95),
}
SEMI = (0.85, 0.55, 0.35)
OPAQUE = (1.0, 0.97, 0.9)


def orbit(az, el):
    az, el = math.radians(az), math.radians(el)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def load(path):
    """The volume as physical values, with its world_from_index affine (voxray's geometry)."""
    img = nibabel.load(str(path))
    data = np.asarray(img.get_fdata(dtype=np.float32), dtype=np.float32)
    return data, img.affine


def build(scene, data_dir, size, threads=None):
    rel, lth, hth, high_op = SCENES[scene]
    data, affine = load(data_dir / rel)
    linear = affine[:3, :3]
    spacing = np.linalg.norm(linear, axis=0)
    direction = linear / spacing
    vmax = float(data.max())

    image = vtk.vtkImageData()
    image.SetDimensions(*data.shape)
    image.SetSpacing(*spacing)
    flat = np.ascontiguousarray(data.transpose(2, 1, 0)).ravel()  # x fastest
    image.GetPointData().SetScalars(numpy_support.numpy_to_vtk(flat, deep=True, array_type=vtk.VTK_FLOAT))

    opacity = vtk.vtkPiecewiseFunction()
    color = vtk.vtkColorTransferFunction()
    ramp = [(float(data.min()), 0.0), (lth, 0.0), (hth, high_op)] + ([(vmax, 1.0)] if vmax > hth else [])
    for value, op in ramp:
        opacity.AddPoint(value, op)
        color.AddRGBPoint(value, *[s + op * (o - s) for s, o in zip(SEMI, OPAQUE)])

    prop = vtk.vtkVolumeProperty()
    prop.SetScalarOpacity(opacity)
    prop.SetColor(color)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOn()
    prop.SetAmbient(0.3)
    prop.SetDiffuse(0.6)
    prop.SetSpecular(0.3)
    prop.SetSpecularPower(20.0)
    # Opacity is given per shortest voxel edge, as voxray's reference distance.
    prop.SetScalarOpacityUnitDistance(float(spacing.min()))

    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(image)
    mapper.AutoAdjustSampleDistancesOff()
    mapper.SetSampleDistance(0.5 * float(spacing.min()))
    mapper.SetImageSampleDistance(1.0)
    mapper.SetMinimumImageSampleDistance(1.0)
    mapper.SetMaximumImageSampleDistance(1.0)
    if threads:
        mapper.SetNumberOfThreads(threads)

    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    # Orientation and origin as a prop matrix: world = origin + direction · (spacing ∘ index).
    m = vtk.vtkMatrix4x4()
    for r in range(3):
        for c in range(3):
            m.SetElement(r, c, direction[r, c])
        m.SetElement(r, 3, affine[r, 3])
    volume.SetUserMatrix(m)

    # The camera and light of BENCH.md around the world box.
    extent = np.array(data.shape, dtype=float) - 1.0
    corners = np.array([[x, y, z] for x in (0, extent[0]) for y in (0, extent[1]) for z in (0, extent[2])])
    world = corners @ linear.T + affine[:3, 3]
    center = world.mean(axis=0)
    radius = float(np.max(np.linalg.norm(world - center, axis=1)))
    eye = center + radius / math.sin(math.radians(13.5)) * orbit(30.0, 20.0)

    renderer = vtk.vtkRenderer()
    renderer.AddVolume(volume)
    renderer.SetBackground(0, 0, 0)
    renderer.AutomaticLightCreationOff()
    light = vtk.vtkLight()
    light.SetLightTypeToSceneLight()
    light.PositionalOff()
    light.SetFocalPoint(*center)
    light.SetPosition(*(center + orbit(60.0, 50.0) * radius * 10.0))
    light.SetColor(1, 1, 1)
    light.SetIntensity(1.0)
    renderer.AddLight(light)
    cam = renderer.GetActiveCamera()
    cam.SetPosition(*eye)
    cam.SetFocalPoint(*center)
    cam.SetViewUp(0, 0, 1)
    cam.SetViewAngle(30.0)
    d = float(np.linalg.norm(eye - center))
    cam.SetClippingRange(max(d - 2 * radius, 0.1), d + 2 * radius)

    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.AddRenderer(renderer)
    window.SetSize(size, size)
    return window


def mapper_of(window):
    """The volume mapper `build` put in the window."""
    return window.GetRenderers().GetFirstRenderer().GetVolumes().GetLastProp().GetMapper()


def vtk_frames(window, frames):
    times = []
    for _ in range(frames):
        # Modified() keeps VTK from reusing anything between frames.
        mapper_of(window).Modified()
        t = time.perf_counter()
        window.Render()
        times.append((time.perf_counter() - t) * 1e3)
    return times


def run_voxray(args):
    """Runs voxray; a failure ends the benchmark with voxray's own message."""
    done = subprocess.run(args, capture_output=True, text=True)
    if done.returncode != 0:
        message = done.stderr.strip() or f"exit status {done.returncode}"
        sys.exit(f"voxray failed ({' '.join(args[1:3])} ...): {message}")
    return done.stdout


def voxray_bench(binary, scene, size, frames, method, data_dir, threads=None):
    args = [str(binary), "bench", "--scene", scene, "--size", str(size), "--frames", str(frames),
            "--method", method, "--data-dir", str(data_dir), "--json"]
    if threads:
        args += ["--threads", str(threads)]
    return json.loads(run_voxray(args).strip().splitlines()[-1])


def save_side_by_side(window, binary, scene, size, method, data_dir, path):
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(window)
    grab.ReadFrontBufferOff()
    grab.Update()
    ours = path.with_name(path.stem + "-voxray.png")
    run_voxray([str(binary), "render", "--scene", scene, "--size", str(size), "--method", method,
                "--data-dir", str(data_dir), "-o", str(ours)])
    reader = vtk.vtkPNGReader()
    reader.SetFileName(str(ours))
    reader.Update()
    # VTK's image on the left, voxray's on the right (both readers and writers keep VTK's row order).
    rgb = vtk.vtkImageExtractComponents()
    rgb.SetInputConnection(grab.GetOutputPort())
    rgb.SetComponents(0, 1, 2)
    append = vtk.vtkImageAppend()
    append.SetAppendAxis(0)
    append.AddInputConnection(rgb.GetOutputPort())
    append.AddInputConnection(reader.GetOutputPort())
    writer = vtk.vtkPNGWriter()
    writer.SetFileName(str(path))
    writer.SetInputConnection(append.GetOutputPort())
    writer.Write()


def whole(lo, hi=None):
    """An argparse type: a whole number from `lo` (to `hi`)."""
    def parse(text):
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if n < lo or (hi is not None and n > hi):
            bound = f"from {lo} to {hi}" if hi is not None else f"at least {lo}"
            raise argparse.ArgumentTypeError(f"{n} is out of range: it must be {bound}")
        return n
    return parse


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", action="append", choices=sorted(SCENES), help="scene(s) [default: all four]")
    ap.add_argument("--size", type=whole(1, 8192), action="append", help="image size(s), 1-8192 [default: 512]")
    ap.add_argument("--method", action="append", choices=["reference", "old", "new"],
                    help="voxray method(s) [default: new and old]")
    ap.add_argument("--frames", type=whole(1), default=5, help="frames per side per round")
    ap.add_argument("--rounds", type=whole(1), default=3, help="alternating rounds")
    ap.add_argument("--data-dir", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--voxray", type=Path, default=ROOT / "target" / "release" / "voxray")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "out")
    ap.add_argument("--json", action="store_true", help="one JSON object per measurement")
    ap.add_argument("--threads", type=whole(1), help="threads for both renderers [default: every core]")
    a = ap.parse_args()
    if not a.voxray.exists():
        sys.exit(f"no voxray binary at {a.voxray}; build it with `cargo build --release` or pass --voxray")
    if a.threads:
        # The fixed-point mapper runs on vtkMultiThreader; cap it as well as the mapper's own count.
        vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(a.threads)
    if not a.data_dir.exists():
        sys.exit(f"no data at {a.data_dir}; pass --data-dir")
    a.out.mkdir(parents=True, exist_ok=True)
    for scene in a.scene or sorted(SCENES):
        for size in a.size or [512]:
            window = build(scene, a.data_dir, size, a.threads)
            vtk_frames(window, 1)  # warm-up
            for method in a.method or ["new", "old"]:
                vtk_ms, ours_ms = [], []
                for _ in range(a.rounds):
                    vtk_ms += vtk_frames(window, a.frames)
                    ours = voxray_bench(a.voxray, scene, size, a.frames, method, a.data_dir, a.threads)
                    ours_ms += ours["ms_all"]
                v, o = statistics.median(vtk_ms), statistics.median(ours_ms)
                # The thread counts each side ran with, as each reports them.
                row = {"scene": scene, "size": size, "method": method, "vtk_ms": v, "voxray_ms": o,
                       "ratio": v / o, "frames": len(vtk_ms),
                       "vtk_threads": mapper_of(window).GetNumberOfThreads(), "voxray_threads": ours["threads"]}
                if a.json:
                    print(json.dumps(row), flush=True)
                else:
                    threads = f"  ({a.threads} thread{'s' if a.threads > 1 else ''})" if a.threads else ""
                    print(f"{scene:9} {size:5}² {method:9} VTK {v:8.1f} ms  voxray {o:8.1f} ms  ratio {v / o:5.2f}×"
                          f"{threads}", flush=True)
            save_side_by_side(window, a.voxray, scene, size, (a.method or ["new"])[0], a.data_dir,
                              a.out / f"vtk-vs-voxray-{scene}-{size}.png")


if __name__ == "__main__":
    main()
