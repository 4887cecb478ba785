"""Error types shared by every stage.

Library code raises these; the shared CLI turns them into a one-line message and exit status 1.
"""


class BeakplanterError(Exception):
    """A data or runtime failure: bad content, no convergence, a simulation that blew up."""


class InputError(BeakplanterError):
    """An input file is missing, malformed or from another schema."""


class SchemaError(InputError):
    """A file declares a schema this reader does not understand."""


class FitError(BeakplanterError):
    """A fit or a model could not be computed."""


class SimulationError(BeakplanterError):
    """A DEM run failed: instability, lost particles, overflow."""


class FailedResult:
    """A falsy result carrying the reason it failed (returned instead of None)."""

    def __init__(self, message: str):
        self.message = message

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.message!r})"
