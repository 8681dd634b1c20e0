"""Sub-commands of the ``iauv`` CLI, one module each with ``register(subparsers)``."""
