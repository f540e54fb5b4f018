"""The replay buffer: games kept whole as segments, sampled as K-step windows.

``ReplayBuffer`` is the buffer (``selfplay.replay.buffer``); ``Batch`` is what ``sample``
returns and ``Windows`` what ``windows`` returns. Inside: the column table (``columns``), the
file format with its migrations (``file_format``), the draws (``sampling``), the K-step
windows and n-step targets (``windows``) and the index of repeated positions (``repeats``).
"""

from selfplay.errors import ReplayError
from selfplay.replay.buffer import ENDS, REPEATED_POSITIONS, ReplayBuffer
from selfplay.replay.repeats import RepeatIndex
from selfplay.replay.sampling import Batch
from selfplay.replay.windows import Windows

__all__ = ["ENDS", "REPEATED_POSITIONS", "Batch", "RepeatIndex", "ReplayBuffer", "ReplayError",
           "Windows"]
