"""Offscreen frames of a simulated gait between the parallel bars (the paper's Fig. 10).

    python -m exojax.experiments.render --config FILE --traces traces.npz --out DIR
    python -m exojax.experiments.render --probe

Replays a C-engine run: from the traces' `qpos0`/`qvel0` it writes the recorded `ctrl` into
`data.ctrl` before every `mj_step`, as the rollout did, so the trunk slides along the bars as it
did in the run. The six joints of every frame are then set to the recorded `q` (exact), and the
replay's own joint angles are compared with it and the largest gap reported: the frames show the
simulated motion, not a re-run that might have drifted. Writes DIR/filmstrip.png (one gait
cycle), DIR/gait.gif (the whole horizon at real time) and DIR/render.json.

MuJoCo reads MUJOCO_GL once, when it is first imported, so a process that has already imported
it cannot switch to an offscreen GL. `exojax.experiments.compare` therefore runs this module in
a child process with MUJOCO_GL set (default `egl`: on a CPU, Mesa's llvmpipe via the Debian
packages libegl1 libegl-mesa0 libgl1-mesa-dri; `osmesa` needs libosmesa6). Without a usable GL
it ends with one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys

import numpy as np

from exojax.runs import command

DEFAULT_GL = "egl"
GL_HINT = (
    "install an offscreen GL (make render-deps: apt-get install libegl1 libegl-mesa0 "
    "libgl1-mesa-dri) or set MUJOCO_GL=osmesa with libosmesa6"
)


class RenderError(RuntimeError):
    """Rendering is not possible here; one line for the user."""


def _import_mujoco():
    """mujoco, or a RenderError naming MUJOCO_GL: an invalid value fails at import time."""
    try:
        import mujoco  # noqa: PLC0415
    except (ImportError, RuntimeError, OSError) as err:
        raise RenderError(_gl_message(err)) from None
    return mujoco


def _gl_message(err: BaseException) -> str:
    detail = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
    gl = os.environ.get("MUJOCO_GL", "")
    return f"cannot render offscreen with MUJOCO_GL={gl or '(unset)'}: {detail}; {GL_HINT}"


def make_renderer(mj_model, height: int, width: int):
    """`mujoco.Renderer`, or a RenderError where no GL context can be made."""
    mujoco = _import_mujoco()
    try:
        renderer = mujoco.Renderer(mj_model, height, width)
    except Exception as err:  # noqa: BLE001  (every GL backend fails with its own type)
        raise RenderError(_gl_message(err)) from None
    return renderer


def probe() -> None:
    """Render one frame of an empty scene; RenderError where that is impossible."""
    mujoco = _import_mujoco()
    mj_model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='1'/></worldbody></mujoco>"
    )
    renderer = make_renderer(mj_model, 32, 32)
    try:
        renderer.update_scene(mujoco.MjData(mj_model))
        renderer.render()
    except Exception as err:  # noqa: BLE001
        raise RenderError(_gl_message(err)) from None
    finally:
        # Closed here, not by the garbage collector at exit, where EGL prints a traceback.
        renderer.close()


def replay(task, tr: dict) -> tuple[np.ndarray, float]:
    """qpos (T, nq) of the run the traces record, and the replay's largest joint gap (rad).

    Args:
        task: the task the traces were recorded on (same model, same horizon).
        tr: traces with `qpos0`, `qvel0`, `ctrl` (T, 6) and `q` (T, 6), as evaluate writes them.
    """
    import mujoco  # noqa: PLC0415

    m, adr = task.mj_model, task.adr
    d = mujoco.MjData(m)
    d.qpos[:] = tr["qpos0"]
    d.qvel[:] = tr["qvel0"]
    d.act[:] = 0.0
    steps = len(tr["ctrl"])
    qpos = np.zeros((steps, m.nq))
    for k in range(steps):
        qpos[k] = d.qpos
        d.ctrl[adr.actuator] = tr["ctrl"][k]
        mujoco.mj_step(m, d)
    gap = float(np.max(np.abs(qpos[:, adr.qpos] - tr["q"])))
    qpos[:, adr.qpos] = tr["q"]
    return qpos, gap


def render_frames(
    mj_model, qpos: np.ndarray, indices, height: int, width: int, camera: str = "side"
) -> list[np.ndarray]:
    """RGB frames (height, width, 3) of the poses qpos[indices], seen from `camera`."""
    import mujoco  # noqa: PLC0415

    d = mujoco.MjData(mj_model)
    renderer = make_renderer(mj_model, height, width)
    frames = []
    try:
        for k in indices:
            d.qpos[:] = qpos[k]
            # mj_forward, not kinematics only: the trackcom camera needs the subtree COM.
            mujoco.mj_forward(mj_model, d)
            renderer.update_scene(d, camera=camera)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames


def render(
    config,
    traces_path: pathlib.Path,
    out: pathlib.Path,
    fps: float = 12.5,
    strip_frames: int = 8,
    title: str = "",
) -> dict:
    """Write filmstrip.png, gait.gif and render.json for the traces; returns render.json."""
    import imageio.v3 as iio  # noqa: PLC0415

    from exojax import config as cfg  # noqa: PLC0415
    from exojax.runs import plots  # noqa: PLC0415

    task = cfg.build_task(config)
    with np.load(traces_path) as data:
        tr = {k: data[k] for k in ("t", "q", "ctrl", "qpos0", "qvel0")}
    qpos, gap = replay(task, tr)
    steps, dt = len(tr["t"]), task.dt
    trunk_x = qpos[:, task.mj_model.jnt_qposadr[_joint(task.mj_model, "trunk_x")]]

    # GIF: the whole horizon at real time.
    stride = max(1, round(1.0 / (fps * dt)))
    gif_idx = list(range(0, steps, stride))
    gif = render_frames(task.mj_model, qpos, gif_idx, 360, 640)
    out.mkdir(parents=True, exist_ok=True)
    iio.imwrite(
        out / "gait.gif", np.stack(gif), extension=".gif", duration=stride * dt * 1000, loop=0
    )

    # Filmstrip: one gait cycle, the second where the horizon holds two (the first starts
    # from rest), cropped to the subject (the camera tracks the centre of mass).
    period = config.gait.period
    start = period if steps * dt >= 2 * period else 0.0
    span = min(period, steps * dt - start)
    times = start + span * np.arange(strip_frames) / strip_frames
    strip_idx = [min(int(round(t / dt)), steps - 1) for t in times]
    # At the offscreen buffer's full 1280 x 720, cut to the subject, whom the side camera
    # (trackcom) keeps at about x = 420..660 px while the legs swing out to 380..700.
    strip = [f[60:620, 300:780] for f in render_frames(task.mj_model, qpos, strip_idx, 720, 1280)]
    # The camera follows the trunk, so its slide along the bars shows as the floor passing
    # by; the labels give it in numbers.
    labels = [f"t = {k * dt:.2f} s, x = {trunk_x[k] - trunk_x[0]:.2f} m" for k in strip_idx]
    plots.filmstrip(strip, labels, out / "filmstrip.png", title=title)

    info = {
        "frames_gif": len(gif),
        "gif_frame_ms": stride * dt * 1000,
        "filmstrip_times_s": [k * dt for k in strip_idx],
        "replay_max_joint_gap_rad": gap,
        "trunk_x_travel_m": float(trunk_x.max() - trunk_x.min()),
        "trunk_x_end_m": float(trunk_x[-1] - trunk_x[0]),
        "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
    }
    (out / "render.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def _joint(mj_model, name: str) -> int:
    import mujoco  # noqa: PLC0415

    return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)


def child_env() -> dict:
    """The environment for a rendering child: MUJOCO_GL defaults to EGL (llvmpipe on a CPU)."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", DEFAULT_GL)
    return env


def run_child(args: list[str]) -> str:
    """Run this module in a child process with an offscreen GL; its stdout, or RenderError."""
    proc = subprocess.run(
        [sys.executable, "-m", "exojax.experiments.render", *args],
        env=child_env(),
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        lines = [line for line in proc.stderr.splitlines() if line.strip()]
        last = lines[-1] if lines else f"exit status {proc.returncode}"
        raise RenderError(last.removeprefix("exojax render: error: "))
    return proc.stdout


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="exojax render", description=__doc__.splitlines()[0])
    p.add_argument("--probe", action="store_true", help="only check that offscreen GL works")
    p.add_argument("--config", type=pathlib.Path, help="experiment TOML or a resolved config.json")
    p.add_argument("--traces", type=pathlib.Path, help="traces.npz (python -m exojax evaluate)")
    p.add_argument("--out", type=pathlib.Path)
    p.add_argument("--title", default="")
    return p


def _load_config(path: pathlib.Path):
    from exojax import config as cfg  # noqa: PLC0415

    if path.suffix == ".json":
        try:
            return cfg.from_dict(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as err:
            raise cfg.ConfigError(f"cannot read config {path}: {err}") from None
    return cfg.load(path)


def _main(argv: list[str] | None) -> int:
    args = _parser().parse_args(argv)
    if args.probe:
        probe()
        return 0
    if args.config is None or args.traces is None or args.out is None:
        raise RenderError("--config, --traces and --out are required (or --probe)")
    _import_mujoco()  # before exojax's modules import it, so a bad MUJOCO_GL is one line
    from exojax import config as cfg  # noqa: PLC0415

    try:
        info = render(_load_config(args.config), args.traces, args.out, title=args.title)
    except (cfg.ConfigError, FileNotFoundError) as err:
        raise RenderError(str(err)) from None
    print(json.dumps(info))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Render, or probe; bad input or no usable GL is one line (which `run_child` reads back)
    and exit status 2."""
    return command.run_command(_main, argv, command="exojax render")


if __name__ == "__main__":
    sys.exit(main())
