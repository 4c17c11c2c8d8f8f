"""viser preference explorer (`legged-cmorl explore`): sliders on the preference simplex drive a live MuJoCo
simulation of the universal policy, streamed to the browser and rendered headlessly."""

import os

# The side view renders offscreen; MuJoCo picks its GL backend when it is first imported, so say EGL before that.
os.environ.setdefault("MUJOCO_GL", "egl")
