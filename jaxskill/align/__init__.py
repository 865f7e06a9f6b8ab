"""Temporal alignment of demonstrations: DTW, soft-DTW, DTW barycenters and generalized time warping.

* :func:`dtw`, :func:`dtw_path`: exact dynamic time warping (the adaptive-skills paper eq. 8,
  ``min ||U R_x - V R_y||^2`` over the replication matrices of monotone, continuous warping paths). The accumulated cost
  ``R[i, j] = c(i, j) + min(R[i-1, j-1], R[i-1, j], R[i, j-1])`` is computed one anti-diagonal
  ``i + j = k`` at a time (each diagonal in one vectorized operation), so ``n + m - 1`` sequential steps
  of ``lax.scan``; the local costs of a diagonal are formed as it is reached, so only the path variant
  stores ``O(n (n + m))`` (one byte per cell). Values follow tslearn: the squared Euclidean local cost,
  and the distance is ``sqrt(R[n-1, m-1])``; the path is backtracked with tslearn's tie-breaking
  (diagonal, then ``(i-1, j)``, then ``(i, j-1)``).
* :func:`soft_dtw`, :func:`soft_dtw_divergence`: soft-DTW (Cuturi & Blondel, ICML 2017), the same
  recursion with ``min`` replaced by ``softmin_gamma(a) = -gamma log sum exp(-a / gamma)``; the value is
  ``R[n-1, m-1]`` (not normalized), as tslearn's ``soft_dtw``. Gradients by autodiff through the scan.
* :func:`dba`: DTW barycenter averaging (Petitjean et al., Pattern Recognition 2011): alternately
  align every sequence to the barycenter and replace each barycenter sample by the mean of the samples
  matched to it; the sum of squared DTW distances never increases.
* :func:`gtw`: generalized time warping of several sequences at once (Zhou & De la Torre, CVPR 2012;
  the adaptive-skills paper eq. 9): minimizes ``sum_i sum_j 1/2 ||V_i^T U_i W_i - V_j^T U_j W_j||^2 + sum_i phi(W_i)``
  alternating a spatial projection ``V_i`` (shared PCA or multiset CCA) with Gauss-Newton
  (Levenberg-Marquardt) steps on the warps, coarse to fine (the residuals blurred over the common axis
  at first). Each warp is a nonnegative combination of monotone ramp bases whose weights sum to one,
  so it is monotone with both ends fixed by construction; it can align to any chosen output length.

The DTW kernels take one pair or batches of pairs (``(..., T, D)``, one call being faster than
``vmap`` of single pairs, which also works); DBA and GTW take one set of sequences (vmap over sets).
Variable lengths are passed as ``x_len`` / ``y_len`` / ``lengths`` with zero- or NaN-padded arrays.
The adaptive-skills paper: "A Learning Framework of Adaptive Manipulative Skills From Human to Robot" (IEEE
Transactions).
"""

from .dba import DBAResult as DBAResult
from .dba import dba as dba
from .dtw import METRICS as METRICS
from .dtw import DTWPath as DTWPath
from .dtw import dtw as dtw
from .dtw import dtw_path as dtw_path
from .dtw import path_to_list as path_to_list
from .gtw import PROJECTIONS as PROJECTIONS
from .gtw import GTWResult as GTWResult
from .gtw import apply_warp as apply_warp
from .gtw import gtw as gtw
from .soft_dtw import soft_dtw as soft_dtw
from .soft_dtw import soft_dtw_divergence as soft_dtw_divergence
