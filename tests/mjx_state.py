"""An MJX data's state alone, in fresh data: the check that a step reads
the state (MuJoCo's integration state) and not the derived quantities the
last forward left, which the rollouts' reset relies on (Drive.init with
forward=False)."""
import mujoco
from mujoco import mjx

# mj_getState's integration state, less the plastic state MJX does not have.
SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION) & ~int(mujoco.mjtState.mjSTATE_PLASTIC)


def state_only(mx: mjx.Model, d: mjx.Data) -> mjx.Data:
  """d's integration state in mjx.make_data(mx): every derived quantity
  zero. One world; vmap it for a batch."""
  return mjx.set_state(mx, mjx.make_data(mx), mjx.get_state(mx, d, SPEC), SPEC)
