"""The BEV-Locator network (see :mod:`bevloc_model.network.model`)."""

from .model import BevLocator, Head, HeadOutput, build_model

__all__ = ["BevLocator", "Head", "HeadOutput", "build_model"]
