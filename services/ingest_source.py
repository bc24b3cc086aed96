"""The ingest's frame sources: ``--source`` as a `stare.vision.video.FrameSource` (files, frame
directories, cameras and streams through `stare.vision.video`, or ``synth:K=V,...`` scenes
rendered directly by `stare.synth`)."""

from __future__ import annotations

from typing import Any


def open_frames(config: Any):
    """The `stare.vision.video.FrameSource` for ``--source``; ``config`` is the ingest's
    `stare.services.ingest.IngestConfig` (its source, fps, loop, timeout and decode_threads)."""
    from stare.vision.live import CameraSource, Prefetch
    from stare.vision.sources import open_source
    from stare.vision.video import GeneratorSource

    spec = config.source or ""
    if spec.startswith("synth:"):
        from stare.synth import SceneSpec, render_frames

        scene = synth_spec(spec, SceneSpec)
        return Prefetch(GeneratorSource(lambda: render_frames(scene), fps=config.fps or
                                        scene.fps, name=spec, loop=config.loop))
    source = open_source(spec, loop=config.loop, fps=config.fps, timeout_s=config.timeout,
                         decode_threads=config.decode_threads)
    # decode the next frame while this one is published (cameras have their own thread)
    return source if isinstance(source, CameraSource) else Prefetch(source)


def synth_spec(spec: str, scene_type: type) -> Any:
    """``synth:seed=0,seconds=20,size=1280x720`` as a ``SceneSpec`` (its own field names;
    ``size=WxH`` sets width and height)."""
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(scene_type)}
    values: dict[str, Any] = {}
    for item in filter(None, spec.removeprefix("synth:").split(",")):
        name, sep, text = item.partition("=")
        name = name.strip().replace("-", "_")
        if not sep:
            raise ValueError(f"bad synth source item {item!r} in {spec!r}: expected NAME=VALUE")
        if name == "size":
            w, _, h = text.partition("x")
            if not (w.strip().isdigit() and h.strip().isdigit()):
                raise ValueError(f"synth setting size must be WIDTHxHEIGHT, got {text!r}")
            values["width"], values["height"] = int(w), int(h)
            continue
        if name not in fields:
            raise ValueError(f"unknown synth source setting {name!r} in {spec!r}; valid: "
                             f"size, {', '.join(sorted(fields))}")
        values[name] = _scalar(name, text.strip(), fields[name].default)
    return scene_type(**values)


def _scalar(name: str, text: str, default: Any) -> Any:
    if isinstance(default, bool):
        if text.lower() not in ("1", "0", "true", "false", "yes", "no", "on", "off"):
            raise ValueError(f"synth setting {name} must be true or false, got {text!r}")
        return text.lower() in ("1", "true", "yes", "on")
    try:
        return int(text) if isinstance(default, int) else float(text)
    except ValueError:
        raise ValueError(f"synth setting {name} must be a number, got {text!r}") from None
