"""Signal floor: the stereo ring buffer and the GCC-PHAT front-end (no tracking, no control)."""

from service.dsp.config import GccPhatConfig, Weighting
from service.dsp.gcc_phat import FrameCheck, GccPhat, GccResult, check_frame
from service.dsp.ring_buffer import RingBuffer

__all__ = [
    "FrameCheck",
    "GccPhat",
    "GccPhatConfig",
    "GccResult",
    "RingBuffer",
    "Weighting",
    "check_frame",
]
