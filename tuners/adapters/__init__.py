"""Outside optimizers behind the ask/tell interface: one module per backend, each an optional extra.

* :mod:`~tuners.adapters.optuna` (``optuna-tpe``, ``optuna-cmaes``, the multi-objective ``optuna-nsga2``; extra
  ``optuna``);
* :mod:`~tuners.adapters.nevergrad` (``ng:<Name>`` for any Nevergrad optimizer; extra ``nevergrad``);
* :mod:`~tuners.adapters._common`: what they share (integer parameters, state by replay, one BLAS thread).

Importing this package needs no extra; a backend registers when its module is imported with its extra
installed (the registry does that, hiding a backend whose extra is missing).
"""

from __future__ import annotations
