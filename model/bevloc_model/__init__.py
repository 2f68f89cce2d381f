"""bevloc_model: BEV-Locator in PyTorch for the bevloc edge runtime.

Modules: :mod:`config` (TOML -> dataclasses), :mod:`data` (dataset shards), :mod:`warp`
(View Fusion tables, the runtime's reference), :mod:`network` (the model), :mod:`loss`,
:mod:`train`, :mod:`evaluate`, :mod:`prune`, :mod:`quantize`, :mod:`export`.
"""

__version__ = "0.1.0"
