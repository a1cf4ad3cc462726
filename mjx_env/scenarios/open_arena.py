"""`open`: the clutter arena with no obstacles and a goal disc: a sanity check
(every controller that drives toward its goal should succeed) and the world of
the motion-primitive tests."""
from __future__ import annotations

from mjx_env import struct
from mjx_env.scenarios import clutter

P, S = struct.param, struct.static


@struct.dataclass
class OpenConfig(clutter.ClutterConfig):
  max_boxes: int = S(0, lo=0, hi=256, doc="box slot budget (static shape)")
  max_pillars: int = S(0, lo=0, hi=256, doc="pillar slot budget (static shape)")
  boxes_min: int = P(0, lo=0, hi=256, doc="boxes per world ~ U{boxes_min..boxes_max}")
  boxes_max: int = P(0, lo=0, hi=256, doc="")
  pillars_min: int = P(0, lo=0, hi=256, doc="pillars per world ~ U{pillars_min..pillars_max}")
  pillars_max: int = P(0, lo=0, hi=256, doc="")
  goal_line: bool = S(False, doc="success on crossing the finish line; false: the goal disc")


generate = clutter.generate
