"""wamt: wide-area motion tracking by fusing the skeletons of many consumer depth sensors."""

from .errors import AdapterError, ConfigError, FrameError, WamtError
from .joints import JOINT_NAMES, N_JOINTS
from .pose import Frame

__all__ = ["AdapterError", "ConfigError", "Frame", "FrameError", "JOINT_NAMES", "N_JOINTS", "WamtError"]
__version__ = "0.1.0"
