"""Rendered VIRAT-style parking-lot scenes (`stare synth`): video plus annotations.

- `SceneSpec`: frame size, rate, length, seed, people at cars, walker lanes.
- `plan_scene(spec) -> ScenePlan`: everything the clip shows, per frame, undrawn.
- `render_frames(spec)`: an iterator of BGR uint8 frames (height, width, 3).
- `write_scene(prefix, spec)`: ``{prefix}.mp4`` and the VIRAT annotation files,
  readable by `stare.virat.load_clip(prefix)`; boxes are in the video's pixels.
- `scene_clip(spec)`: the same annotations as an in-memory `stare.virat.Clip`.

OpenCV is used only in this package.
"""

from stare.synth.render import render_frames, render_plan
from stare.synth.scene import CarPlan, PersonPlan, ScenePlan, check_scene, plan_scene
from stare.synth.spec import SceneSpec
from stare.synth.write import WrittenScene, annotation_records, scene_clip, write_scene

__all__ = [
    "CarPlan",
    "PersonPlan",
    "ScenePlan",
    "SceneSpec",
    "WrittenScene",
    "annotation_records",
    "check_scene",
    "plan_scene",
    "render_frames",
    "render_plan",
    "scene_clip",
    "write_scene",
]
