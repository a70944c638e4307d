"""Running: rollouts, ensembles, the chunked driver (``simulate``, ``resume``) and fits.
Imports everything below it, nothing of ``viz`` or ``cli``."""
