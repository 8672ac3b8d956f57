"""``contextnav bench sim``: rendered frames per second and episode generation time.

Frames: one generated scene, a scripted walk (forward/turn actions with collision) rendered at the given
resolution, RGB + depth + instance ids per frame (the work the service does per step, minus the bus).
Episode generation: ``--episodes`` coin-seen episodes from fresh seeds (building, furnishing, geodesics,
captions; no rendering), seconds per episode.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulator: frames per second and episode generation time")
    p.add_argument("--frames", type=int, default=200, help="frames to render")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--episodes", type=int, default=20, help="episodes to generate")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--threads", type=int, default=0, help="ray-casting threads (0 = all cores)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bench.stats import summarize, table
    from contextnav.errors import CliError
    from services.sim.episodes import generate
    from services.sim.motion import AgentPose, step
    from services.sim.render import CameraSpec, Renderer
    from services.sim.scene import build_scene

    if args.frames < 1 or args.episodes < 1:
        raise CliError("--frames and --episodes must be >= 1")
    if not (16 <= args.width <= 4096 and 16 <= args.height <= 4096):
        raise CliError("--width/--height must be within 16..4096")
    scene = build_scene(args.seed)
    t0 = time.perf_counter()
    renderer = Renderer(scene.mesh, CameraSpec(width_px=args.width, height_px=args.height), threads=args.threads)
    build_s = time.perf_counter() - t0
    import numpy as np

    ii, jj = np.nonzero(scene.navigable)
    x, y = scene.grid.to_world(ii[len(ii) // 2], jj[len(jj) // 2])
    pose = AgentPose(float(x), float(y), 0.0)
    plan = ["forward", "forward", "turn_left", "forward", "forward", "forward", "turn_right", "forward"]
    times, cpu = [], []
    for k in range(args.frames):
        t, c = time.perf_counter(), time.process_time()
        renderer.render(pose.x_m, pose.y_m, pose.yaw_rad)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        res = step(pose, plan[k % len(plan)], scene.is_navigable)
        pose = res.pose if not res.collided else step(res.pose, "turn_left", scene.is_navigable).pose
    total = sum(times)
    fr = summarize([t * 1000 for t in times])
    t = time.perf_counter()
    es = generate("coin-seen", args.episodes, seed=10_000 + args.seed)
    gen_s = time.perf_counter() - t
    out = {"frames_per_s": round(args.frames / total, 2), "frame_ms_median": round(fr["median"], 2),
           "frame_ms_p95": round(fr["p95"], 2),
           # CPU seconds of this process per frame (all threads): what the frame costs on an idle machine
           # with as many cores as the ray caster uses; wall-clock figures above include other load.
           "frame_cpu_ms_median": round(summarize([c * 1000 for c in cpu])["median"], 2),
           "load_avg_1m": round(os.getloadavg()[0], 2), "width": args.width, "height": args.height,
           "triangles": len(scene.mesh.triangles), "scene_build_s": round(build_s, 3),
           "episode_gen_s": round(gen_s / len(es.episodes), 4), "episodes": len(es.episodes),
           "episodes_total_s": round(gen_s, 3)}
    if args.json:
        print(json.dumps(out))
    else:
        print(table(["measure", "median", "p95", "n"],
                    [["frame render, ms", fr["median"], fr["p95"], fr["n"]]]))
        print(f"frames/s {out['frames_per_s']} at {args.width}x{args.height} ({out['triangles']} triangles)")
        print(f"episode generation {out['episode_gen_s']} s/episode ({len(es.episodes)} in {gen_s:.2f} s)")
    return 0
