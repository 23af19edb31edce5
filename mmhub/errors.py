"""The errors that mean bad input: the CLI prints them as one line and exits with status 2.

Kept in a module of their own that imports nothing, so every command can catch them without
loading the code that raises them.
"""


class DatasetError(RuntimeError):
    """A dataset that is missing, damaged, or not what the command needs."""


class CheckpointError(RuntimeError):
    """A policy folder that is missing, corrupt, or does not fit its config."""


class ConfigError(ValueError):
    """A policy config value of the wrong type or out of its field's range."""


class TrainingError(RuntimeError):
    """A training run that could not produce a policy (e.g. its validation loss was never finite)."""


class UnknownNameError(KeyError):
    """A suite or family name that is not registered."""

    def __str__(self) -> str:  # KeyError quotes its message; a user should read it plainly
        return str(self.args[0])


# ValueError covers bad frames (schema.FrameError), bad options (suite.OptionError) and bad config
# values (ConfigError); FileExistsError a dataset or run that is already there
USER_ERRORS: tuple[type[Exception], ...] = (
    DatasetError,
    CheckpointError,
    TrainingError,
    UnknownNameError,
    FileNotFoundError,
    FileExistsError,
    ValueError,
)
