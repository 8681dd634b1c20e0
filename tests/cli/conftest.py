"""Fixtures of the command-line tests (the helpers live in ``cli_helpers``, a unique module
name: several test folders have a conftest.py)."""

from cli_helpers import in_tmp, photo_rgb

__all__ = ["in_tmp", "photo_rgb"]
