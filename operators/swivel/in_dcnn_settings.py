"""What the ``in_dcnn`` operator's parameters name of the method (:mod:`operators.swivel.in_dcnn`): its update
rules, drift triggers and expansions, its settings' defaults (:data:`DEFAULTS`), and the shipped weights; apart
from the method, so that checking a pipeline needs no torch.

>>> WEIGHTS.name
'in_dcnn.pt'
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

WEIGHTS = Path(__file__).parent / "weights" / "in_dcnn.pt"
"""The shipped IN-DCNN, trained on the ``train`` trajectory of ``recordings/swivel.mcap`` with the defaults."""

Trigger = Literal["paper", "adwin", "page_hinkley"]
Expansion = Literal["sample", "training"]
Update = Literal["paper", "guarded"]
Challenger = Literal["always", "on_drift"]


@dataclass(frozen=True)
class INDCNNSettings:
    """Every setting of :class:`operators.swivel.in_dcnn.INDCNN` with its default, in one place: the signatures of
    the method and of its parts take their defaults from :data:`DEFAULTS`, and so do the ``in_dcnn`` operator's
    parameters, so that a default changed here changes everywhere. What each means is said by the part that takes
    it: ``update``, ``fc_epochs``, ``incremental_loss``, ``subset_dropout`` by ``INDCNN``; ``trigger``, ``xi``,
    ``zeta``, ``quantile``, ``drift_window`` by ``QueryStrategy``; ``prior``, ``span``, ``margin``,
    ``min_samples``, ``max_samples``, ``pool_size``, ``challenger`` by ``GuardedHead``; ``expansion``, ``epochs``,
    ``batch_size``, ``lr``, ``seed`` by ``NoUpdateCNN``.

    >>> DEFAULTS.update, DEFAULTS.trigger, DEFAULTS.zeta
    ('paper', 'paper', 500)
    """

    update: Update = "paper"
    fc_epochs: int = 30
    incremental_loss: bool = False
    subset_dropout: tuple[float, float, float] | None = None
    trigger: Trigger = "paper"
    xi: float = 0.4
    zeta: int = 500
    quantile: float = 0.99
    drift_window: int = 150
    prior: float = 1.0
    span: int = 5
    margin: float = 0.1
    min_samples: int = 20
    max_samples: int = 400
    pool_size: int = 8
    challenger: Challenger = "always"
    expansion: Expansion = "sample"
    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    seed: int = 0


DEFAULTS = INDCNNSettings()
"""The method's defaults: the paper's update rule and query strategy (the ``in_dcnn`` operator chooses ours)."""
