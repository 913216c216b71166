"""The navigation agents' policies as TensorDict modules (:mod:`navhrl.agents.policies`)."""

from navhrl.agents.policies import FlatPolicy, HeldMove, HierarchicalPolicy, exploring

__all__ = ["FlatPolicy", "HeldMove", "HierarchicalPolicy", "exploring"]
