"""pytest plugin (registered through the ``pytest11`` entry point).

Placeholder until the plugin issue lands: it registers nothing, so that the
entry point declared in ``pyproject.toml`` always imports.
"""
