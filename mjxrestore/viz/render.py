"""Videos of clips with MuJoCo's offscreen renderer: one humanoid, or two side by side.

Each clip is drawn as the simulated humanoid (`humanoid.mjcf.build_model`) posed by its qpos
(`motion.kinematics.to_qpos`), so what you see is exactly the body the physics uses. Two clips
(degraded vs restored, reference vs simulated) are rendered as two panels of the same size, one
after the other with one renderer, and put next to each other: no doubled model to keep in sync.

The camera tracks the pelvis: it looks at the pelvis track smoothed over `follow_seconds` (so jitter
in a clip stays visible instead of being followed) from a fixed distance, elevation and azimuth. By
default both panels use the first clip's camera, so an offset or drift of the second clip shows.

Headless OpenGL: MuJoCo picks its backend from MUJOCO_GL when `mujoco` is first imported.
Unless MUJOCO_GL (or `backend`) names one, `select_gl` takes the first that makes a context on
this machine: EGL (NVIDIA's driver on a GPU, Mesa's on a CPU), then OSMesa; with neither, one
line says what to install (`INSTALL_GL`).
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import subprocess
import sys
import warnings

import imageio_ffmpeg
import jax
import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageSequence

from mjxrestore.humanoid.mjcf import build_model
from mjxrestore.motion.clip import Clip
from mjxrestore.motion.kinematics import to_qpos
from mjxrestore.motion.processing import resample

GL_BACKENDS = ("egl", "osmesa", "glfw")
_FILE_KINDS = {".mp4": "mp4", ".gif": "gif"}
INSTALL_GL = ("install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri; it "
              "runs on a CPU) or OSMesa (apt-get install libosmesa6), or on a GPU its driver's "
              "EGL, then choose with --gl or MUJOCO_GL=egl|osmesa")


class RenderError(RuntimeError):
    """No OpenGL context for MuJoCo's renderer; the message says which backend and what to
    install."""


# --- OpenGL backend ------------------------------------------------------------------------------

_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"


@functools.cache
def gl_works(backend: str) -> bool:
    """Whether MuJoCo makes a `backend` context here, tried in a child process (about a second,
    once per process): PyOpenGL fixes its platform at its first import, so a failed try in this
    process would pin it, and MuJoCo's half-made context prints a traceback when collected."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = backend
    try:
        return subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              timeout=120).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@functools.cache
def default_gl() -> str:
    """The headless backend for this machine: the first of EGL (NVIDIA's, or Mesa's on a CPU)
    and OSMesa that makes a context; a RenderError saying what to install when neither does."""
    for backend in ("egl", "osmesa"):
        if gl_works(backend):
            return backend
    raise RenderError(f"render: no headless OpenGL here (neither EGL nor OSMesa made a "
                      f"context): {INSTALL_GL}")


def select_gl(backend: str | None = None) -> str:
    """Make MuJoCo's Renderer use `backend` (default: MUJOCO_GL if it names one, else
    `default_gl()`) and return its name.

    MuJoCo reads MUJOCO_GL once, when it is imported (test set-ups set it to 'disable'); if that
    choice differs and PyOpenGL is not loaded yet, MuJoCo's GL context module is re-read with the
    new setting. PyOpenGL fixes its platform when first imported, so a process that already
    rendered with another backend cannot switch: that is an error.
    """
    env = os.environ.get("MUJOCO_GL", "").strip().lower()
    want = (backend or (env if env in GL_BACKENDS else default_gl())).lower()
    if want not in GL_BACKENDS:
        raise ValueError(f"render: OpenGL backend must be one of {GL_BACKENDS}, got {want!r}")
    if want != "glfw" and not gl_works(want):
        raise RenderError(f"render: cannot create a {want} OpenGL context here: {INSTALL_GL}")
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    opengl_loaded = "OpenGL" in sys.modules
    if want != "glfw" and platform not in ("", want):
        if opengl_loaded:
            raise RenderError(f"render: PyOpenGL is already loaded for platform {platform!r}; "
                               f"cannot switch to {want!r} in this process (set MUJOCO_GL={want} "
                               f"before importing mujoco)")
        del os.environ["PYOPENGL_PLATFORM"]
    os.environ["MUJOCO_GL"] = want
    ctx = sys.modules.get("mujoco.rendering.classic.gl_context")
    if ctx is not None and getattr(ctx, "_MUJOCO_GL", None) != want:
        if opengl_loaded and platform and platform != want:
            raise RenderError(f"render: MuJoCo already rendered with {platform!r}; cannot "
                               f"switch to {want!r} in this process")
        importlib.reload(ctx)
    return want


def _renderer(model, height: int, width: int):
    vis = model.vis.global_
    vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
    model.vis.headlight.ambient[:] = 0.3  # the model's own lights leave the camera side dark
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as e:  # noqa: BLE001 - re-raised with what to install
        reason = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        raise RenderError(f"render: cannot create a {os.environ.get('MUJOCO_GL')} OpenGL context "
                          f"({reason}): {INSTALL_GL}") from None


# --- camera --------------------------------------------------------------------------------------


def smooth_track(points, fps: float, seconds: float):
    """Centred moving average of a track [T, 3] over a window of `seconds` (edges held), [T, 3]."""
    points = np.asarray(points, np.float64)
    half = int(round(0.5 * seconds * fps))
    if half <= 0 or len(points) < 2:
        return points.copy()
    padded = np.concatenate([np.repeat(points[:1], half, 0), points,
                             np.repeat(points[-1:], half, 0)], 0)
    kernel = np.ones(2 * half + 1) / (2 * half + 1)
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid")
                     for k in range(points.shape[1])], -1)


def camera_track(root_pos, fps: float, follow_seconds: float = 0.5, height: float = 0.9):
    """Look-at points [T, 3]: the smoothed pelvis xy at a fixed height (m), so vertical errors
    (floating, sinking) move the body, not the camera."""
    target = smooth_track(root_pos, fps, follow_seconds)
    target[:, 2] = height
    return target


def heading_deg(local_rot0) -> float:
    """Heading (degrees about z) of the pelvis rotation [4] (w, x, y, z): the direction the
    pelvis' x axis (forward) points in the ground plane."""
    w, x, y, z = np.asarray(local_rot0, np.float64)
    fx = 1.0 - 2.0 * (y * y + z * z)
    fy = 2.0 * (x * y + w * z)
    return float(np.degrees(np.arctan2(fy, fx)))


# --- frames --------------------------------------------------------------------------------------


def _qpos(clip) -> np.ndarray:
    return np.asarray(jax.device_get(to_qpos(clip.root_pos, clip.local_rot)), np.float64)


def _hold_last(x: np.ndarray, n: int) -> np.ndarray:
    """x [T, ...] extended to n frames by repeating its last frame."""
    if len(x) >= n:
        return x[:n]
    return np.concatenate([x, np.repeat(x[-1:], n - len(x), 0)], 0)


def _label(img: np.ndarray, text: str) -> np.ndarray:
    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    draw.rectangle([0, 0, 7 * len(text) + 8, 15], fill=(0, 0, 0))
    draw.text((4, 2), text, fill=(255, 255, 255))
    return np.asarray(im)


def render_frames(clips, width: int = 480, height: int = 360, fps: float | None = None,
                  labels=None, distance: float = 4.0, elevation: float = -15.0,
                  azimuth: float | None = None, follow: str = "first",
                  follow_seconds: float = 0.5, backend: str | None = None,
                  humanoid_config=None) -> np.ndarray:
    """Render one or more clips as panels side by side, [T, height, width * len(clips), 3] uint8.

    Args:
      clips: a Clip or a sequence of Clips (same fps after resampling to `fps`). A shorter clip
        holds its last pose until the longest one ends (a simulation that stopped early).
      width, height: pixels of one panel.
      fps: resample every clip to this rate first (None keeps the first clip's rate).
      labels: optional text drawn in each panel's corner (one per clip).
      distance, elevation: camera distance (m) and elevation (degrees, negative looks down).
      azimuth: camera azimuth (degrees); default: from the first clip's left side at frame 0.
      follow: "first" (every panel uses the first clip's camera) or "each" (own pelvis track).
      follow_seconds: smoothing window of the pelvis track (s).
      backend: OpenGL backend ('egl', 'osmesa'); see `select_gl`.
      humanoid_config: `HumanoidConfig` for the model (default config).
    """
    clips = [clips] if isinstance(clips, Clip) else list(clips)
    if not clips:
        raise ValueError("render: need at least one clip")
    if width < 16 or height < 16:
        raise ValueError(f"render: width and height must be >= 16 pixels, got {width}x{height}")
    if follow not in ("first", "each"):
        raise ValueError(f"render: follow must be 'first' or 'each', got {follow!r}")
    if labels is not None and len(labels) != len(clips):
        raise ValueError(f"render: got {len(labels)} labels for {len(clips)} clips")
    rate = float(fps or clips[0].fps)
    clips = [c if abs(c.fps - rate) < 1e-9 else resample(c, rate) for c in clips]
    T = max(c.num_frames for c in clips)
    qpos = [_hold_last(_qpos(c), T) for c in clips]
    roots = [_hold_last(np.asarray(c.root_pos, np.float64), T) for c in clips]
    looks = [camera_track(r, rate, follow_seconds) for r in roots]
    if follow == "first":
        looks = [looks[0]] * len(clips)
    az = heading_deg(np.asarray(clips[0].local_rot[0, 0])) + 90.0 if azimuth is None else azimuth

    select_gl(backend)

    model = build_model(humanoid_config)
    data = mujoco.MjData(model)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.elevation, cam.azimuth = distance, elevation, az
    renderer = _renderer(model, height, width)
    out = np.empty((T, height, width * len(clips), 3), np.uint8)
    try:
        for t in range(T):
            for k in range(len(clips)):
                data.qpos[:] = qpos[k][t]
                mujoco.mj_kinematics(model, data)
                cam.lookat[:] = looks[k][t]
                renderer.update_scene(data, camera=cam)
                img = renderer.render()
                if labels is not None:
                    img = _label(img, str(labels[k]))
                out[t, :, k * width:(k + 1) * width] = img
    finally:
        renderer.close()
    return out


# --- files ---------------------------------------------------------------------------------------


def video_kind(path: str) -> str:
    """'mp4' or 'gif' from the file extension (ValueError otherwise)."""
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in _FILE_KINDS:
        raise ValueError(f"render: {path}: output must end in .mp4 or .gif, got '{ext or 'none'}'")
    return _FILE_KINDS[ext]


@contextlib.contextmanager
def _spawning():
    """Silence JAX's fork warning while ffmpeg starts: subprocess execs the child at once, so
    none of JAX's threads run in it."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
        yield


def _even(frames: np.ndarray) -> np.ndarray:
    """Pad [T, H, W, 3] by one edge row/column where H or W is odd (H.264 with yuv420p)."""
    _, H, W, _ = frames.shape
    return np.pad(frames, ((0, 0), (0, H % 2), (0, W % 2), (0, 0)), mode="edge")


def write_video(frames: np.ndarray, path: str, fps: float) -> str:
    """Write frames [T, H, W, 3] uint8 to an .mp4 (H.264 via imageio-ffmpeg's bundled ffmpeg) or
    .gif (Pillow) file; written under a temporary name and renamed, so a failure leaves nothing."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"render: {path}: frames must be [T>0, H, W, 3] uint8, got "
                         f"{frames.shape} {frames.dtype}")
    if not fps > 0:
        raise ValueError(f"render: {path}: fps must be > 0, got {fps}")
    kind = video_kind(path)
    path = os.path.abspath(os.fspath(path))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = os.path.join(os.path.dirname(path), f".tmp-{os.getpid()}-{os.path.basename(path)}")
    try:
        if kind == "mp4":
            frames = _even(frames)
            T, H, W, _ = frames.shape
            writer = imageio_ffmpeg.write_frames(tmp, (W, H), fps=fps, codec="libx264",
                                                 pix_fmt_out="yuv420p", macro_block_size=1,
                                                 quality=8, output_params=["-f", "mp4"])
            with _spawning():
                writer.send(None)
            for f in frames:
                writer.send(np.ascontiguousarray(f))
            writer.close()
        else:
            images = [Image.fromarray(f) for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(int(round(1000.0 / fps)), 20), loop=0, optimize=False)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def read_video(path: str) -> np.ndarray:
    """Frames [T, H, W, 3] uint8 of an .mp4 or .gif file (to check what was written)."""
    kind = video_kind(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"render: {path}: no such file")
    if kind == "mp4":
        gen = imageio_ffmpeg.read_frames(path)
        with _spawning():
            meta = next(gen)
        W, H = meta["size"]
        return np.stack([np.frombuffer(b, np.uint8).reshape(H, W, 3) for b in gen])

    with Image.open(path) as im:
        return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])


def render_video(clips, path: str, width: int = 480, height: int = 360, fps: float | None = None,
                 **kwargs) -> str:
    """Render clips (see `render_frames`) to an .mp4 or .gif at `path`; returns the path.

    Example:
      render_video([degraded, restored], "compare.mp4", labels=["input", "restored"])
    """
    video_kind(path)  # fail on a bad extension before rendering

    first = clips if isinstance(clips, Clip) else list(clips)[0]
    rate = float(fps or first.fps)
    frames = render_frames(clips, width=width, height=height, fps=rate, **kwargs)
    return write_video(frames, path, rate)
