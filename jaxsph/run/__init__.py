"""Running: rollouts, ensembles, the chunked driver (``simulate``, ``resume``) and fits.
Imports everything below it, nothing of ``viz`` or ``cli``. The checkpoint schemes of a
rollout (``core.checkpoints``) are importable from here."""
from ..core.checkpoints import (AutoCheckpoint, CheckpointScheme, NestedCheckpoint, NoCheckpoint,
                                StepCheckpoint, checkpoint_scheme)

__all__ = ["AutoCheckpoint", "CheckpointScheme", "NestedCheckpoint", "NoCheckpoint",
           "StepCheckpoint", "checkpoint_scheme"]
