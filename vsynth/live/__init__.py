"""Live (streaming) synthesis: audio arrives in chunks, lower-face frames come out a few frames later.

* :mod:`~vsynth.live.synthesiser` - :class:`LiveSynthesiser`, the offline stages made causal with a
  fixed lag (it calls the same stage functions as :mod:`vsynth.synthesis`);
* :mod:`~vsynth.live.frontend` - the model's acoustic front end with running normalisation;
* :mod:`~vsynth.live.stream` - :class:`PhoneStream`, the phones known so far;
* :mod:`~vsynth.live.align` - a typed transcript aligned to the stream as it arrives;
* :mod:`~vsynth.live.posteriors` - the fixed-lag state posteriors MLPG blends;
* :mod:`~vsynth.live.frame` - :class:`LiveFrame`, one decided output frame.
"""

from vsynth.live.align import AlignedPhoneStream, TranscriptAligner, aligned_phone_stream
from vsynth.live.frame import LiveFrame
from vsynth.live.frontend import CausalFrontEnd
from vsynth.live.stream import PhoneStream
from vsynth.live.synthesiser import LiveSynthesiser

__all__ = ["AlignedPhoneStream", "CausalFrontEnd", "LiveFrame", "LiveSynthesiser", "PhoneStream",
           "TranscriptAligner", "aligned_phone_stream"]
