"""The contact geometry of eval/experiments/contacts.py: where on the body a
robot touches an obstacle, and how far that point is from its lidar."""
import math

import jax.numpy as jnp
import numpy as np
import pytest

from eval.experiments.contacts import contact, lidar_view
from mjx_env import world as world_lib


def _pillar_world(xy, r):
  w = world_lib.empty(1, 1)
  return w.replace(pillar_pos=jnp.array([xy], jnp.float32), pillar_radius=jnp.array([r], jnp.float32),
                   pillar_valid=jnp.array([True]))


@pytest.mark.parametrize("yaw, bearing", [(0.0, 90.0), (math.pi / 2, 0.0), (math.pi, -90.0), (-math.pi / 2, 180.0)])
def test_bearing_of_a_pillar_at_the_robots_left(yaw, bearing):
  cp, b = contact(_pillar_world((1.0, 2.2), 0.05), np.array([1.0, 2.0, yaw]), 0.0)
  np.testing.assert_allclose(cp, [1.0, 2.15], atol=1e-5)
  assert abs((b - bearing + 180.0) % 360.0 - 180.0) < 1e-3


def test_contact_on_a_box_face():
  w = world_lib.empty(1, 0)
  w = w.replace(box_pos=jnp.array([[0.0, -0.3]], jnp.float32), box_half=jnp.array([[1.0, 0.1]], jnp.float32),
                box_yaw=jnp.zeros(1, jnp.float32), box_valid=jnp.array([True]),
                box_pos_to=jnp.array([[0.0, -0.3]], jnp.float32))
  cp, b = contact(w, np.array([0.2, 0.0, 0.0]), 0.0)
  np.testing.assert_allclose(cp, [0.2, -0.2], atol=1e-5)
  assert abs(b + 90.0) < 1e-3


def test_lidar_behind_the_centre_sees_a_side_contact_farther():
  # TurtleBot3: lidar 3.2 cm behind the centre, footprint radius 0.105 m.
  d, b = lidar_view(np.array([0.0, 0.0, math.pi / 2]), np.array([-0.105, 0.0]), (-0.032, 0.0, 0.172))
  assert d == pytest.approx(math.hypot(0.105, 0.032))
  assert b == pytest.approx(math.atan2(0.105, 0.032))   # left of the lidar, ahead of its 90 deg ray
