"""gatepose.app: the application layer (``gatepose demo``).

The only package that combines the simulator, the runtime, the mappers and the
evaluation; only :mod:`gatepose.cli` imports it. Nothing is imported here.
"""
