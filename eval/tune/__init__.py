"""`batchnav tune`: a controller's float parameters tuned with CMA-ES
(evosax), every generation's candidates x episodes in one compiled program on
common worlds, the result checked on held-out worlds (docs/tuning.md).

`objective.py` the objectives and constraints (numpy, from the episode
columns); `search.py` the ES loop on a plain function (`optimize`), its
checkpoint and resume, the rollout objective and the held-out check;
`plots.py` tuning.png; `command.py` the command line (`add_tune_parser`,
`cmd_tune`).
"""
