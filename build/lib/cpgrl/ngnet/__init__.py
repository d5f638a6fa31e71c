"""Normalized Gaussian network trained by on-line EM (Sato & Ishii 2000)."""

from cpgrl.ngnet.model import NGnet, NGnetConfig

__all__ = ["NGnet", "NGnetConfig"]
