"""Imports sinmdm's BVH and glTF outputs into Blender (headless) and checks them against
sinmdm's own forward kinematics.

Usage: blender -b --factory-startup --python scripts/clients/blender_check.py -- FILE ...
(Debian: `apt-get install -y blender python3-numpy`; the glTF importer needs NumPy.)
Each FILE (.bvh, .glb, .gltf) needs FILE.fk.json beside it, written by
`sinmdm inspect FILE --fk-json FILE.fk.json`.

Checks per file: joint (bone) count, frame count, frame rate (relative 1e-4) and the world
position of every joint (pose-bone head) on every frame within 1e-3 x body height.
* BVH is imported with identity axes (axis_forward='Y', axis_up='Z'), scale 1, the scene frame
  rate taken from the file (update_scene_fps), so Blender's world space is the file's space.
* glTF is imported by the bundled importer, which turns glTF's Y-up into Blender's Z-up:
  glTF (x, y, z) = Blender (x, z, -y). The scene frame rate is set to the file's before the
  import, so every keyframe must land on a whole frame, one frame apart. End Site nodes
  (extras.end_site_of, which Blender keeps as custom properties) are not counted as joints.
Prints one line per file and a summary; exits 1 if any check fails.
"""

import json
import math
import os
import sys

import bpy

TOL = 1e-3


def patch_bvh_importer():
    """Debian's Blender 3.4 runs on Python 3.11, where the bundled BVH importer's
    `open(path, 'rU')` is an error (the 'U' mode was removed in 3.11). Give that module an
    `open` that drops the 'U'; nothing else changes."""
    import builtins

    import io_anim_bvh.import_bvh as importer

    def open_without_u(file, mode="r", *args, **kwargs):
        return builtins.open(file, mode.replace("U", ""), *args, **kwargs)

    importer.open = open_without_u


def patch_gltf_importer():
    """The glTF importer of Blender 3.4 uses `numpy.bool`, which NumPy 1.24 (Debian bookworm's
    python3-numpy, which Debian's Blender runs on) removed; restore the alias."""
    import numpy

    if "bool" not in numpy.__dict__:
        numpy.bool = bool


def clear_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def armature():
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if not arms:
        raise RuntimeError("no armature was imported")
    return arms[0]


def keyframe_frames(obj):
    """Sorted distinct keyframe x positions of the object's action."""
    action = obj.animation_data.action if obj.animation_data else None
    if action is None:
        raise RuntimeError("the armature has no action")
    xs = set()
    for fc in action.fcurves:
        for k in fc.keyframe_points:
            xs.add(round(k.co.x, 4))
    return sorted(xs)


def world_heads(arm, frame, to_fk):
    scene = bpy.context.scene
    whole = math.floor(frame)
    scene.frame_set(int(whole), subframe=frame - whole)
    mw = arm.matrix_world
    return {pb.name: to_fk(mw @ pb.head) for pb in arm.pose.bones}


def check(path, fk):
    clear_scene()
    scene = bpy.context.scene
    is_bvh = path.lower().endswith(".bvh")
    if is_bvh:
        patch_bvh_importer()
        bpy.ops.import_anim.bvh(
            filepath=path,
            axis_forward="Y",
            axis_up="Z",
            global_scale=1.0,
            frame_start=1,
            use_fps_scale=False,
            update_scene_fps=True,
            update_scene_duration=True,
            rotate_mode="NATIVE",
        )
        to_fk = lambda v: (v.x, v.y, v.z)
    else:
        fps = fk["fps"]
        scene.render.fps = int(round(fps))
        scene.render.fps_base = scene.render.fps / fps
        patch_gltf_importer()
        bpy.ops.import_scene.gltf(filepath=path)
        to_fk = lambda v: (v.x, v.z, -v.y)
    arm = armature()
    bones = [b for b in arm.data.bones if "end_site_of" not in b.keys()]
    frames = keyframe_frames(arm)
    fps = scene.render.fps / scene.render.fps_base
    steps = [b - a for a, b in zip(frames, frames[1:])]
    if is_bvh:
        # Keys sit one scene frame apart; the rate is the scene's, set from the file.
        rate = fps
    else:
        # The importer converts seconds with the scene rate: whole-frame spacing means the
        # file's keyframe times are k / fps.
        spacing = sum(steps) / len(steps) if steps else 1.0
        rate = fps / spacing
    uneven = max((abs(s - 1.0) for s in steps), default=0.0)
    worst = (0.0, 0, "")
    missing = []
    names = {b.name for b in arm.data.bones}
    for j in fk["joints"]:
        if j not in names:
            missing.append(j)
    if not missing:
        for f in range(min(len(frames), fk["frames"])):
            heads = world_heads(arm, frames[f], to_fk)
            for j, name in enumerate(fk["joints"]):
                p = fk["positions"][f][j]
                q = heads[name]
                e = math.dist(p, q)
                if e > worst[0]:
                    worst = (e, f, name)
    return {
        "joints": len(bones),
        "frames": len(frames),
        "fps": rate,
        "uneven": uneven,
        "missing": missing,
        "worst": worst,
    }


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    if not argv:
        print("usage: blender -b --python blender_check.py -- FILE ...")
        sys.exit(2)
    passes = failures = 0
    for path in argv:
        name = os.path.basename(path)
        try:
            with open(path + ".fk.json") as f:
                fk = json.load(f)
            r = check(os.path.abspath(path), fk)
            tol = TOL * fk["height"]
            problems = []
            if r["joints"] != len(fk["joints"]):
                problems.append(f"joints {r['joints']} != {len(fk['joints'])}")
            if r["frames"] != fk["frames"]:
                problems.append(f"frames {r['frames']} != {fk['frames']}")
            if abs(r["fps"] - fk["fps"]) > 1e-4 * fk["fps"] or r["uneven"] > 1e-3:
                problems.append(f"fps {r['fps']} != {fk['fps']} (key spacing off by {r['uneven']:.2e} frames)")
            if r["missing"]:
                problems.append("bones not found: " + ", ".join(r["missing"][:5]))
            err, frame, joint = r["worst"]
            if err > tol:
                problems.append(f"position error {err:.2e} > {tol:.2e} at frame {frame}, {joint}")
            line = (
                f"blender {bpy.app.version_string} {name}: joints {r['joints']}/{len(fk['joints'])}, "
                f"frames {r['frames']}/{fk['frames']}, fps {r['fps']:.4f}/{fk['fps']:.4f}, "
                f"max position error {err:.2e} ({err / fk['height']:.2e} x height)"
            )
            if problems:
                failures += 1
                print(f"FAIL {line}: " + "; ".join(problems), flush=True)
            else:
                passes += 1
                print(f"PASS {line}", flush=True)
        except Exception as e:  # one broken file must not hide the others
            failures += 1
            print(f"FAIL blender {name}: {type(e).__name__}: {e}", flush=True)
    print(f"blender: {passes} passed, {failures} failed", flush=True)
    sys.exit(1 if failures else 0)


main()
