"""The exceptions the CLI turns into a one-line message: what a user can cause, and a cluster lost."""


class InputError(ValueError):
    """Bad input: a file, a field or an option. The message names it and says why."""


class ClusterLost(RuntimeError):
    """The Dask scheduler went away mid-study (killed, its host down). Not a bug, not bad input:
    the finished runs are checkpointed, and the same command resumes once the cluster is back."""
