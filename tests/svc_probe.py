"""A tiny service for the runtime tests (run as a script: ``python tests/svc_probe.py``).

It echoes every `StepTracks` of ``--camera`` to ``keys.tracks(--echo-camera)`` (reliable)
and sleeps ``--slow-s`` on each frame of ``--camera`` (droppable), counting both.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass

import msgspec

from stare.schemas import keys
from stare.schemas.messages import Image, StepTracks
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    run_service,
    setting,
)


@dataclass(frozen=True, kw_only=True)
class ProbeConfig(ServiceConfig):
    slow_s: float = setting(0.0, "seconds each frame handler sleeps", min=0.0, max=5.0)
    echo_camera: str = setting("echo", "camera id of the echoed tracks")


def setup(svc: Service) -> None:
    config: ProbeConfig = svc.config  # type: ignore[assignment]
    echo_key = keys.tracks(config.echo_camera)

    def on_tracks(msg: StepTracks) -> None:
        svc.count("tracks")
        svc.publish(echo_key, msgspec.structs.replace(msg, camera_id=config.echo_camera))

    def on_frame(msg: Image) -> None:
        svc.count("frames")
        time.sleep(config.slow_s)

    svc.subscribe(keys.tracks(config.camera), on_tracks)
    svc.subscribe(keys.frames(config.camera), on_frame)


def main(config: ProbeConfig) -> int:
    return run_service("probe", config, setup)


if __name__ == "__main__":
    sys.exit(main(config_or_exit(ProbeConfig, prog="svc_probe")))
