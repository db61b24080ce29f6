"""IN-DCNN: the elbow swivel angle of a human-like arm from the 6-D hand pose, learnt incrementally, and the
baselines it is compared with (Su et al., Table I).

- :mod:`~operators.swivel.in_dcnn.method`: the method, :class:`INDCNN`, under the paper's update rule or ours.
- :mod:`~operators.swivel.in_dcnn.network`: the network it starts from, trained once (:class:`NoUpdateCNN`), and
  what every model of the comparison shares (:class:`SwivelModel`, :func:`expand`, :func:`seeded`, :func:`fit`).
- :mod:`~operators.swivel.in_dcnn.query`: when an update is due (:class:`QueryStrategy`: eq. 13, or a detector).
- :mod:`~operators.swivel.in_dcnn.guarded`: our update rule of the FC layer (:class:`GuardedHead`).
- :mod:`~operators.swivel.in_dcnn.baselines`: the comparison's other models (:class:`DCNN`,
  :class:`RetrainedDCNN`, :class:`FFNN`, :class:`CFNN`, :class:`LSTMRegressor`, :class:`PreviousAngle`, :class:`RLSHeadCNN`).
- :mod:`~operators.swivel.in_dcnn.evaluation`: Table I's models, data and prequential RMSE.
- ``python -m operators.swivel.in_dcnn`` (:mod:`~operators.swivel.in_dcnn.__main__`): ``train`` regenerates the
  shipped weights (:data:`WEIGHTS`) byte for byte, ``evaluate`` prints Table I.

Their public names are importable from here. The ``in_dcnn`` operator (:mod:`operators.swivel.in_dcnn_op`) adapts
:class:`INDCNN` to a stream.
"""

from operators.swivel.in_dcnn.baselines import CFNN, DCNN, FFNN, LSTMRegressor, PreviousAngle, RetrainedDCNN, RLSHeadCNN
from operators.swivel.in_dcnn.evaluation import MODELS, SETTLE, evaluate, load_trajectories
from operators.swivel.in_dcnn.guarded import GuardedHead
from operators.swivel.in_dcnn.method import INDCNN
from operators.swivel.in_dcnn.network import NoUpdateCNN, Squeezed, SwivelModel, expand, fit, seeded
from operators.swivel.in_dcnn.query import QueryStrategy
from operators.swivel.in_dcnn_settings import WEIGHTS

__all__ = [
    "CFNN",
    "DCNN",
    "FFNN",
    "INDCNN",
    "MODELS",
    "SETTLE",
    "WEIGHTS",
    "GuardedHead",
    "LSTMRegressor",
    "NoUpdateCNN",
    "QueryStrategy",
    "PreviousAngle",
    "RLSHeadCNN",
    "RetrainedDCNN",
    "Squeezed",
    "SwivelModel",
    "evaluate",
    "expand",
    "fit",
    "load_trajectories",
    "seeded",
]
