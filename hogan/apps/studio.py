"""HOGAN Studio: move the hand, the object and the camera of a source image and watch HOGAN redraw it.

    python -m hogan.apps.studio                  # http://127.0.0.1:7860, the shipped model
    python -m hogan.apps.studio --port 8000 --checkpoint runs/x/export.pt

A local web page (Gradio; it binds to 127.0.0.1 unless ``--host`` says otherwise, has no public
share link unless ``--share``, sends no analytics and needs no network). Pick a source (a
synthetic sample of the model's training distribution, or upload an image with its HO-3D-style
``.pkl`` or DexYCB-style ``.npz`` annotation; see :mod:`hogan.apps.studio_sources`), then set:

* per-finger **curl** and **spread**, the **wrist** rotation, the **object**'s rotation and
  offset relative to the hand, and a **camera orbit** of up to +-30 degrees (what each does:
  :mod:`hogan.apps.studio_pose`);
* an **object texture** edit: a text or an uploaded logo, its position (u, v) and width
  (:func:`hogan.apps.edit_texture.edit_texture_image`).

The page shows source | coarse | generated (optionally the target keypoints and masks) and
updates on every change; one update is the target side of the model only (the source side is
cached, see :mod:`hogan.apps.studio_engine`). **Add keyframe** stores the current setting and
**Record GIF** renders the interpolation between the keyframes as an animated GIF. A bad upload
or setting shows a message on the page (a warning and the Messages box), never a traceback; the
terminal keeps the traceback of anything unexpected.

Needs the ``studio`` extra (``pip install -e .[studio]``). PyTorch gets one CPU core less than the
machine has (``--threads``; see :func:`default_threads`): the browser needs one.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import threading
import time
from collections import OrderedDict
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from hogan.apps.studio_engine import STAGES, StudioEngine, TextureEdit
from hogan.apps.studio_pose import FINGERS, MAX_ORBIT_DEG, Controls, controls_from_dict, interpolate_controls
from hogan.utils.cli import USER_ERRORS, error_line, run_cli
from hogan.utils.errors import ConfigError, DataError

# No usage statistics, whatever gradio's own default (read when gradio is imported).
os.environ["GRADIO_ANALYTICS_ENABLED"] = "False"

__all__ = ["Studio", "build_app", "launch", "main", "controls_of", "slider_values", "default_threads", "SLIDERS",
           "DEFAULT_PORT"]

log = logging.getLogger("hogan.studio")

DEFAULT_PORT = 7860
#: The most frames one recording may have.
MAX_RECORD_FRAMES = 240
#: Uploaded logos are shrunk to at most this many pixels a side.
MAX_LOGO_SIDE = 512

#: The pose sliders in the order of the handlers' arguments: ``(name, label, minimum, maximum, step)``;
#: names are ``<Controls field>.<index>``; object offsets are shown in centimetres.
SLIDERS: Tuple[Tuple[str, str, float, float, float], ...] = tuple(
    [(f"curl.{i}", f"{f} curl", -1.0, 1.0, 0.05) for i, f in enumerate(FINGERS)]
    + [(f"spread.{i}", f"{f} spread", -1.0, 1.0, 0.05) for i, f in enumerate(FINGERS)]
    + [(f"wrist.{i}", f"wrist {a} (deg)", -90.0, 90.0, 1.0) for i, a in enumerate("xyz")]
    + [(f"obj_rot.{i}", f"object rotation {a} (deg)", -180.0, 180.0, 1.0) for i, a in enumerate("xyz")]
    + [(f"obj_offset.{i}", f"object offset {a} (cm)", -5.0, 5.0, 0.1) for i, a in enumerate("xyz")]
    + [("orbit.0", "camera azimuth (deg)", -MAX_ORBIT_DEG, MAX_ORBIT_DEG, 1.0),
       ("orbit.1", "camera elevation (deg)", -MAX_ORBIT_DEG, MAX_ORBIT_DEG, 1.0)])


def default_threads() -> int:
    """PyTorch threads for the studio: the CPU count less one, within 1..4.

    The browser showing the page and the web server usually run on the same machine; an OpenMP
    team that wants every core waits at each of an update's hundreds of parallel regions for
    whichever of its threads the browser took the core from (on two cores: about 0.8 s an update
    with two threads against 0.07 s with one, measured in headless Chromium). 128x128 convolutions
    gain little beyond a few threads.
    """
    return max(1, min(4, (os.cpu_count() or 1) - 1))


def controls_of(values: Sequence[float]) -> Controls:
    """:class:`Controls` from slider values in :data:`SLIDERS` order (offsets in cm -> metres).

    Raises ``ValueError`` for a wrong count or a value out of range (naming the field)."""
    if len(values) != len(SLIDERS):
        raise ValueError(f"expected {len(SLIDERS)} slider values, got {len(values)}")
    fields: Dict[str, List[float]] = {}
    for (name, _, _, _, _), v in zip(SLIDERS, values):
        field, _ = name.split(".")
        if v is None:
            v = 0.0
        v = float(v) / 100.0 if field == "obj_offset" else float(v)
        fields.setdefault(field, []).append(v)
    return controls_from_dict(fields)


def slider_values(controls: Controls) -> List[float]:
    """The inverse of :func:`controls_of`."""
    out = []
    for name, *_ in SLIDERS:
        field, i = name.split(".")
        v = getattr(controls, field)[int(i)]
        out.append(v * 100.0 if field == "obj_offset" else v)
    return out


def _prepare_logo(image: Optional[np.ndarray]) -> Optional[np.ndarray]:
    """An uploaded logo as ``(h, w, 3|4)`` uint8, at most :data:`MAX_LOGO_SIDE` a side (None stays None)."""
    import cv2

    if image is None:
        return None
    a = np.asarray(image)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, 2)
    if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[0] < 1 or a.shape[1] < 1:
        raise DataError(f"the logo must be an RGB or RGBA image, got an array of shape {a.shape}")
    if a.dtype != np.uint8:
        a = np.clip(a, 0, 255).astype(np.uint8)
    side = max(a.shape[:2])
    if side > MAX_LOGO_SIDE:
        f = MAX_LOGO_SIDE / side
        a = cv2.resize(a, (max(1, round(a.shape[1] * f)), max(1, round(a.shape[0] * f))), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(a)


class Studio:
    """The studio's state and handlers, independent of the page (the tests call them directly).

    One :class:`StudioEngine` serves every browser session. Every PyTorch call (loading the
    model, the sources, each update) runs on one long-lived compute thread, one at a time: the
    page's handlers run on the web server's worker threads and wait for it. Keeping all of
    PyTorch's work on one thread keeps one OpenMP thread team; a second team (another thread
    running parallel ops) makes libgomp throttle its spin-waiting and roughly doubles the time of
    an update on two cores. Each session remembers its source by key (``"synthetic:<seed>"`` or
    ``"upload:<n>"``) and the engine switches when a session's source is not the loaded one.

    Args:
        model: a :class:`hogan.inference.HOGANInference` with a generator, or a function of no
            arguments returning one (then called on the compute thread: what the command line does).
        num_samples: how many synthetic sources to offer (seeds ``0 .. num_samples - 1``; 0 when
            the model was not trained on the synthetic set).
        out_dir: where recordings are written (default: a new temporary folder).
    """

    def __init__(self, model, num_samples: int = 8, out_dir: Optional[str] = None):
        from concurrent.futures import ThreadPoolExecutor

        self._compute = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hogan-studio-compute")
        self.model = self.call(model) if callable(model) and not hasattr(model, "pipeline") else model
        self.engine = self.call(StudioEngine, self.model)
        self.synthetic = self.model.config.data.name == "synthetic" and num_samples > 0
        self.num_samples = int(num_samples) if self.synthetic else 0
        self._samples: "OrderedDict[str, Dict[str, Any]]" = OrderedDict()
        self._uploads = 0
        self.loaded_key: Optional[str] = None
        self.out_dir = out_dir or tempfile.mkdtemp(prefix="hogan_studio_")
        self._records = 0

    def call(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` on the compute thread (directly when already on it); its
        result, or its exception re-raised here."""
        if threading.current_thread().name.startswith("hogan-studio-compute"):
            return fn(*args, **kwargs)
        return self._compute.submit(fn, *args, **kwargs).result()

    def close(self) -> None:
        """Stop the compute thread (after the calls already submitted)."""
        self._compute.shutdown(wait=True)

    # ---------------------------------------------------------------- sources
    @property
    def source_choices(self) -> List[str]:
        return [f"synthetic sample {i}" for i in range(self.num_samples)]

    def default_key(self) -> Optional[str]:
        return "synthetic:0" if self.num_samples else None

    @staticmethod
    def key_of_choice(choice: str) -> str:
        """``"synthetic sample 3"`` -> ``"synthetic:3"``."""
        try:
            return f"synthetic:{int(str(choice).rsplit(' ', 1)[1])}"
        except (IndexError, ValueError):
            raise ValueError(f"unknown source {choice!r}") from None

    def sample(self, key: str) -> Dict[str, Any]:
        """The source sample of ``key`` (synthetic ones made on first use; uploads kept, the last 8)."""
        return self.call(self._sample, key)

    def _sample(self, key: str) -> Dict[str, Any]:
        from hogan.apps.studio_sources import synthetic_source

        if key in self._samples:
            self._samples.move_to_end(key)
            return self._samples[key]
        kind, _, ident = key.partition(":")
        if kind != "synthetic" or not self.synthetic:
            raise DataError(f"the source {key!r} is no longer loaded; upload it again")
        seed = int(ident)
        if not 0 <= seed < self.num_samples:
            raise ValueError(f"synthetic sample {seed} is not offered (0..{self.num_samples - 1})")
        s = synthetic_source(self.model, seed)
        self._samples[key] = s
        return s

    def add_upload(self, image_path: str, annotation_path: str) -> Tuple[str, List[str]]:
        """Load an upload (:func:`hogan.apps.studio_sources.load_upload`), check that the hand or
        the object is visible, make it the engine's source and return ``(key, notes)``."""
        return self.call(self._add_upload, image_path, annotation_path)

    def _add_upload(self, image_path: str, annotation_path: str) -> Tuple[str, List[str]]:
        from hogan.apps.studio_sources import load_upload

        sample, notes = load_upload(self.model, image_path, annotation_path)
        self.engine.set_source(sample)
        vis = self.engine.source_visibility()
        if vis["hand"] == 0 and vis["object"] == 0:
            self.loaded_key = None
            raise DataError("neither the hand nor the object of the annotation falls inside the image; check that "
                            "the annotation belongs to this image (camMat / K, the pose's camera frame)")
        self._uploads += 1
        key = f"upload:{self._uploads}"
        self._samples[key] = sample
        self.loaded_key = key
        while sum(k.startswith("upload:") for k in self._samples) > 8:
            del self._samples[next(k for k in self._samples if k.startswith("upload:"))]
        for part in ("hand", "object"):
            if vis[part] == 0:
                notes.append(f"the {part} is not visible in the image")
        return key, notes

    def _select(self, key: Optional[str]) -> None:
        """Make ``key`` the engine's source (on the compute thread)."""
        if key is None:
            raise DataError("no source: pick a synthetic sample or upload an image with its annotation")
        if self.loaded_key != key:
            self.engine.set_source(self._sample(key))
            self.loaded_key = key

    # ---------------------------------------------------------------- rendering
    def render(self, key: Optional[str], controls: Controls, edit: Optional[TextureEdit] = None,
               keypoints: bool = False, masks: bool = False):
        """One update: :class:`~hogan.apps.studio_engine.StudioResult` of ``controls`` on source ``key``."""
        return self.call(self._render, key, controls, edit, keypoints, masks)

    def _render(self, key, controls, edit, keypoints, masks):
        self._select(key)
        self.engine.set_texture_edit(edit)
        return self.engine.update(controls, keypoints=keypoints, masks=masks)

    def visible_texture_centre(self, key: Optional[str]) -> Tuple[float, float]:
        """``(u, v)`` of the object texture most seen in the last update of source ``key``."""
        def run():
            self._select(key)
            return self.engine.visible_texture_centre()

        return self.call(run)

    def record(self, key: Optional[str], keys: Sequence[Controls], steps: int, fps: float,
               edit: Optional[TextureEdit] = None, keypoints: bool = False, masks: bool = False) -> str:
        """Render the interpolation of the keyframes ``keys`` (``steps`` frames per segment) as a
        GIF at ``fps``; returns its path. Raises ``ValueError`` for fewer than 2 keyframes, more
        than :data:`MAX_RECORD_FRAMES` frames or a bad ``fps``."""
        from hogan.apps.common import write_gif

        if len(keys) < 2:
            raise ValueError("add at least two keyframes before recording (set the sliders, then Add keyframe)")
        if not (isinstance(fps, (int, float)) and 0 < fps <= 50):
            raise ValueError(f"fps must be in (0, 50], got {fps!r}")
        settings = interpolate_controls(list(keys), int(steps))
        if len(settings) > MAX_RECORD_FRAMES:
            raise ValueError(f"{len(settings)} frames is too many for one recording (at most {MAX_RECORD_FRAMES}); use "
                             f"fewer steps or keyframes")
        frames = []
        for c in settings:
            strip = self.render(key, c, edit, keypoints, masks).strip
            frames.append(torch.from_numpy(strip).permute(2, 0, 1).float() / 127.5 - 1.0)
        self._records += 1
        path = os.path.join(self.out_dir, f"studio_recording_{self._records:03d}.gif")
        write_gif(path, frames, fps=float(fps))
        return path


def _edit_of(mode: str, text: str, logo: Optional[np.ndarray], u: float, v: float, scale: float) -> Optional[TextureEdit]:
    """The texture edit the page describes (None for ``mode == "none"``)."""
    if mode == "text":
        return TextureEdit(text=text, pos=(float(u), float(v)), scale=float(scale)) if text and text.strip() else None
    if mode == "logo":
        if logo is None:
            raise DataError("choose a logo image to paste (or set the texture edit to 'text' or 'none')")
        return TextureEdit(logo=logo, pos=(float(u), float(v)), scale=float(scale))
    return None


def _timing_line(t: Dict[str, float]) -> str:
    parts = " · ".join(f"{s.replace('_', ' ')} {t.get(s, 0.0):.1f}" for s in STAGES)
    return f"update {t.get('total', 0.0):.1f} ms ({parts} ms)"


def build_app(studio: Studio):
    """The Gradio page of ``studio`` (a ``gr.Blocks``; not launched)."""
    import gradio as gr

    theme = gr.themes.Default(font=["ui-sans-serif", "system-ui", "sans-serif"],
                              font_mono=["ui-monospace", "Consolas", "monospace"])

    def fail(exc: BaseException) -> str:
        """The page's message for ``exc``: the one-line error for user errors, a pointer to the
        terminal (which gets the traceback) for anything else."""
        if isinstance(exc, USER_ERRORS):
            msg = error_line(exc)
        else:
            log.exception("HOGAN Studio: unexpected error")
            msg = f"error: unexpected {type(exc).__name__} (the traceback is in the terminal running the studio)"
        gr.Warning(msg)
        return msg

    def update(state, mode, text, u, v, scale, show_kp, show_masks, *values):
        try:
            edit = _edit_of(mode, text, state.get("logo"), u, v, scale)
            res = studio.render(state.get("source"), controls_of(values), edit, bool(show_kp), bool(show_masks))
            return res.strip, "", _timing_line(res.timings)
        except Exception as exc:  # noqa: BLE001 -- every failure becomes a message on the page
            return gr.skip(), fail(exc), gr.skip()

    def update_keeping_notes(*args):
        """:func:`update` that leaves the Messages box as it is on success (it holds the upload's notes)."""
        strip, msg, timing_ = update(*args)
        return strip, (gr.skip() if msg == "" else msg), timing_

    with gr.Blocks(title="HOGAN Studio", analytics_enabled=False, delete_cache=(900, 3600)) as app:
        state = gr.State({"source": studio.default_key(), "logo": None, "keys": []})
        gr.Markdown("## HOGAN Studio\nMove the hand, the object and the camera; HOGAN redraws the source image "
                    "(source | coarse | generated).")
        with gr.Row():
            with gr.Column(scale=1, min_width=260):
                source = gr.Dropdown(studio.source_choices, value=(studio.source_choices or [None])[0],
                                     label="Source", elem_id="studio-source", interactive=bool(studio.source_choices))
                with gr.Accordion("Upload a source", open=not studio.source_choices, elem_id="studio-upload"):
                    up_image = gr.File(label="Image (PNG / JPEG)", type="filepath", elem_id="studio-upload-image")
                    up_ann = gr.File(label="Annotation: HO-3D-style .pkl or DexYCB-style .npz", type="filepath",
                                     elem_id="studio-upload-annotation")
                    up_btn = gr.Button("Use upload", elem_id="studio-use-upload")
                show_kp = gr.Checkbox(label="show keypoints", value=False, elem_id="studio-keypoints")
                show_masks = gr.Checkbox(label="show masks", value=False, elem_id="studio-masks")
                reset = gr.Button("Reset pose", elem_id="studio-reset")
            with gr.Column(scale=3):
                output = gr.Image(label="source | coarse | generated", type="numpy", format="png", interactive=False,
                                  elem_id="studio-output", buttons=["download"])
                timing = gr.Markdown("", elem_id="studio-timing")
                messages = gr.Textbox(label="Messages", value="", interactive=False, lines=2, elem_id="studio-messages")
        by_name = {}
        groups = (("Fingers", ("curl", "spread")), ("Hand and object", ("wrist", "obj_rot", "obj_offset")),
                  ("Camera orbit", ("orbit",)))
        with gr.Row():
            for title, fields in groups:
                with gr.Column(min_width=240):
                    gr.Markdown(f"### {title}")
                    for name, label, lo, hi, step in SLIDERS:
                        if name.split(".")[0] in fields:
                            by_name[name] = gr.Slider(lo, hi, value=0.0, step=step, label=label,
                                                      elem_id=f"studio-{name.replace('.', '-')}")
            with gr.Column(min_width=240):
                gr.Markdown("### Object texture")
                mode = gr.Radio(["none", "text", "logo"], value="none", label="edit", elem_id="studio-texture-mode")
                text = gr.Textbox(value="HOGAN", label="text", elem_id="studio-texture-text")
                logo = gr.Image(label="logo (PNG, alpha respected)", type="numpy", image_mode="RGBA",
                                elem_id="studio-logo", sources=["upload"])
                tex_u = gr.Slider(0.0, 1.0, value=0.5, step=0.01, label="position u", elem_id="studio-texture-u")
                tex_v = gr.Slider(0.0, 1.0, value=0.5, step=0.01, label="position v", elem_id="studio-texture-v")
                tex_scale = gr.Slider(0.05, 1.0, value=0.4, step=0.01, label="width", elem_id="studio-texture-scale")
                place = gr.Button("Move to the visible side", elem_id="studio-texture-place")
        sliders = [by_name[name] for name, *_ in SLIDERS]
        with gr.Row():
            with gr.Column(scale=1, min_width=260):
                gr.Markdown("### Record")
                add_key = gr.Button("Add keyframe", elem_id="studio-add-keyframe")
                clear_keys = gr.Button("Clear keyframes", elem_id="studio-clear-keyframes")
                key_info = gr.Textbox(value="0 keyframes", label="keyframes", interactive=False, elem_id="studio-keyinfo")
                steps = gr.Slider(1, 30, value=8, step=1, label="frames per segment", elem_id="studio-steps")
                fps = gr.Slider(1, 30, value=8, step=1, label="fps", elem_id="studio-fps")
                rec = gr.Button("Record GIF", variant="primary", elem_id="studio-record")
            with gr.Column(scale=3):
                gif = gr.Image(label="recording", type="filepath", interactive=False, elem_id="studio-recording")
                gif_file = gr.File(label="download the recording", interactive=False, elem_id="studio-recording-file")

        texture_inputs = [mode, text, tex_u, tex_v, tex_scale]
        view_inputs = [state] + texture_inputs + [show_kp, show_masks] + sliders
        outputs = [output, messages, timing]
        triggers = ([s.change for s in sliders] + [c.change for c in (mode, tex_u, tex_v, tex_scale, show_kp, show_masks)]
                    + [text.submit, text.blur])
        gr.on(triggers, update, inputs=view_inputs, outputs=outputs, trigger_mode="always_last",
              show_progress="hidden", concurrency_limit=1, concurrency_id="studio")
        app.load(update, inputs=view_inputs, outputs=outputs, show_progress="hidden", concurrency_id="studio")

        def pick_source(choice, st):
            try:
                st = dict(st, source=studio.key_of_choice(choice))
                return st, ""
            except Exception as exc:  # noqa: BLE001
                return st, fail(exc)

        source.input(pick_source, [source, state], [state, messages]).then(
            update, inputs=view_inputs, outputs=outputs, show_progress="hidden", concurrency_id="studio")

        def use_upload(image_path, ann_path, st):
            try:
                key, notes = studio.add_upload(image_path, ann_path)
                if notes:
                    gr.Info("; ".join(notes))
                return dict(st, source=key), "; ".join(notes)
            except Exception as exc:  # noqa: BLE001
                return st, fail(exc)

        up_btn.click(use_upload, [up_image, up_ann, state], [state, messages], concurrency_id="studio").then(
            update_keeping_notes, inputs=view_inputs, outputs=outputs, show_progress="hidden", concurrency_id="studio")

        def set_logo(image, st):
            try:
                return dict(st, logo=_prepare_logo(image)), ""
            except Exception as exc:  # noqa: BLE001
                return dict(st, logo=None), fail(exc)

        logo.change(set_logo, [logo, state], [state, messages]).then(
            update, inputs=view_inputs, outputs=outputs, show_progress="hidden", concurrency_id="studio")

        reset.click(lambda: [0.0] * len(sliders), None, sliders)

        def place_edit(st):
            try:
                u, v = studio.visible_texture_centre(st.get("source"))
                return round(u, 2), round(v, 2), ""
            except Exception as exc:  # noqa: BLE001
                return gr.skip(), gr.skip(), fail(exc)

        place.click(place_edit, [state], [tex_u, tex_v, messages])

        def add_keyframe(st, *values):
            try:
                c = controls_of(values)
                keys = list(st.get("keys", [])) + [c.to_dict()]
                return dict(st, keys=keys), f"{len(keys)} keyframes", ""
            except Exception as exc:  # noqa: BLE001
                return st, gr.skip(), fail(exc)

        add_key.click(add_keyframe, [state] + sliders, [state, key_info, messages])
        clear_keys.click(lambda st: (dict(st, keys=[]), "0 keyframes"), [state], [state, key_info])

        def record(st, mode_, text_, u, v, scale, kp, ms, steps_, fps_):
            try:
                edit = _edit_of(mode_, text_, st.get("logo"), u, v, scale)
                keys = [controls_from_dict(k) for k in st.get("keys", [])]
                path = studio.record(st.get("source"), keys, int(steps_), float(fps_), edit, bool(kp), bool(ms))
                return path, path, f"recorded {len(interpolate_controls(keys, int(steps_)))} frames to {path}"
            except Exception as exc:  # noqa: BLE001
                return gr.skip(), gr.skip(), fail(exc)

        rec.click(record, [state] + texture_inputs + [show_kp, show_masks, steps, fps], [gif, gif_file, messages],
                  concurrency_id="studio")
        app.studio_theme = theme
    return app


def launch(app, host: str = "127.0.0.1", port: int = DEFAULT_PORT, share: bool = False, block: bool = True,
           quiet: bool = False) -> str:
    """Start the page; returns its local URL (``block``: serve until interrupted, then close).

    ``port=0`` asks the operating system for a free port."""
    if port == 0:
        import socket

        with socket.socket() as s:
            s.bind((host, 0))
            port = s.getsockname()[1]
    _, url, share_url = app.launch(server_name=host, server_port=port, share=share, prevent_thread_lock=True,
                                   inbrowser=False, quiet=True, show_error=False, ssr_mode=False, mcp_server=False,
                                   theme=getattr(app, "studio_theme", None), footer_links=[])
    if not quiet:
        print(f"[hogan] HOGAN Studio running on {url}" + (f" (public link: {share_url})" if share_url else ""), flush=True)
    if block:
        try:
            app.block_thread()  # until Ctrl-C (it closes the server itself)
        except KeyboardInterrupt:  # a second Ctrl-C while it was closing
            pass
        finally:
            app.close()
    return url


def main(argv=None) -> int:
    from hogan.inference import DEFAULT_CHECKPOINT

    p = argparse.ArgumentParser(prog="python -m hogan.apps.studio", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT, help="model (default: %(default)s)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default: %(default)s, this machine only)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="port (default: %(default)s; 0: a free one)")
    p.add_argument("--share", action="store_true", help="also open a public gradio.live link (off by default)")
    p.add_argument("--samples", type=int, default=8, help="synthetic sources offered (default: %(default)s)")
    p.add_argument("--threads", type=int, default=None,
                   help="CPU threads for PyTorch (default: the CPU count less one for the browser and the web server, "
                        "1 to 4)")
    args = p.parse_args(argv)
    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be in 0..65535, got {args.port}")
    if args.samples < 0:
        raise ConfigError(f"--samples must be >= 0, got {args.samples}")
    if args.threads is not None and args.threads < 1:
        raise ConfigError(f"--threads must be >= 1, got {args.threads}")
    torch.set_num_threads(args.threads or default_threads())
    if not os.path.isfile(args.checkpoint):
        raise ConfigError(f"--checkpoint: {args.checkpoint} not found (train one with `python train.py`)")
    import importlib.util

    if importlib.util.find_spec("gradio") is None:
        raise ConfigError("HOGAN Studio needs gradio: pip install -e .[studio]")
    from hogan.apps.common import load_inference

    t0 = time.perf_counter()
    studio = Studio(lambda: load_inference(args.checkpoint, device=args.device), num_samples=args.samples)
    print(f"[hogan] model loaded in {time.perf_counter() - t0:.1f} s ({torch.get_num_threads()} PyTorch threads); "
          f"recordings go to {studio.out_dir}", flush=True)
    try:
        launch(build_app(studio), host=args.host, port=args.port, share=args.share)
    finally:
        studio.close()
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
