"""BP-AR-HMM segmentation of demonstrations into shared behaviours (eq. 1-7 of "A Learning Framework of
Adaptive Manipulative Skills From Human to Robot", IEEE Transactions, the adaptive-skills paper; the model of
Fox, Sudderth, Jordan, Willsky 2009, "Sharing features among dynamical systems with beta processes").

:func:`segment` runs the sampler with the options of a :class:`SegmentConfig` and returns a
:class:`SegmentResult`. Modules, one idea each:

* :mod:`~jaxskill.segment.preprocessing`: smoothing, subsampling and scaling (:func:`preprocess`);
* :mod:`~jaxskill.segment.mniw`: the matrix-normal inverse-Wishart prior of the VAR dynamics;
* :mod:`~jaxskill.segment.hmm`: forward filtering, backward sampling and Viterbi decoding;
* :mod:`~jaxskill.segment.model`: the model (eq. 1-7), its likelihoods and its collapsed score;
* :mod:`~jaxskill.segment.moves`: the MCMC moves of a sweep;
* :mod:`~jaxskill.segment.stream`: the sweeps' random variates;
* :mod:`~jaxskill.segment.sampler`: sweeps, chains and :func:`segment`;
* :mod:`~jaxskill.segment.config`, :mod:`~jaxskill.segment.result`, :mod:`~jaxskill.segment.metrics`: the
  options, the result, and :func:`hamming_error` and :func:`boundary_f1` against ground truth.
"""

from .config import SegmentConfig as SegmentConfig
from .hmm import backward_sample as backward_sample
from .hmm import ffbs as ffbs
from .hmm import forward_filter as forward_filter
from .hmm import viterbi as viterbi
from .metrics import boundary_f1 as boundary_f1
from .metrics import hamming_error as hamming_error
from .mniw import MNIW as MNIW
from .mniw import mniw_log_marginal as mniw_log_marginal
from .mniw import mniw_logpdf as mniw_logpdf
from .mniw import mniw_posterior as mniw_posterior
from .mniw import mniw_prior as mniw_prior
from .mniw import mniw_sample as mniw_sample
from .preprocessing import Preprocessed as Preprocessed
from .preprocessing import preprocess as preprocess
from .result import SegmentResult as SegmentResult
from .result import labels_to_boundaries as labels_to_boundaries
from .sampler import segment as segment

__all__ = ["Preprocessed", "preprocess", "MNIW", "mniw_prior", "mniw_posterior", "mniw_sample", "mniw_logpdf",
           "mniw_log_marginal", "forward_filter", "backward_sample", "ffbs", "viterbi", "SegmentConfig",
           "SegmentResult", "segment", "hamming_error", "boundary_f1", "labels_to_boundaries"]
