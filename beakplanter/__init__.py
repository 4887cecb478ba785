"""Shared plumbing for the beakplanter stages: CLI options, errors, provenance, atomic writes.

Nothing stage-specific lives here.
"""

__version__ = "0.1.0"
