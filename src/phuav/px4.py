"""``phuav.px4`` is :mod:`phuav.bridges.px4` (so that ``import phuav.px4`` works)."""

import sys

from phuav.bridges import px4 as _px4

sys.modules[__name__] = _px4
