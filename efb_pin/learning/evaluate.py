"""``efb_pin.learning.evaluate``, the import path the README documents: the trials live in
:mod:`efb_pin.evaluation.trials`."""

from ..evaluation.trials import *  # noqa: F403
from ..evaluation.trials import __all__  # noqa: F401
