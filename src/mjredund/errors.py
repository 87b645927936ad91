"""The error family that the command line turns into one line and exit status 2."""


class MjRedundError(ValueError):
    """Bad input: the message says what is wrong and, where it can, what would be right."""


class ModelError(MjRedundError):
    """A model that does not follow the model conventions of models/README.md."""


class ParameterError(MjRedundError):
    """A solver or command-line parameter outside its valid range."""
