"""The bench: the `piezo-bench` command, the node runner and bag tools."""

__all__: list[str] = []
