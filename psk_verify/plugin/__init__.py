"""The pytest plugin's helpers: ``expect`` (the ``[expect]`` table and its comparison with a
result) and ``cases`` (reading case files, running one against its expectations).

The plugin itself (hooks, fixtures, ``machine_variants``) is :mod:`psk_verify.pytest_plugin`,
the module the ``pytest11`` entry point names; it re-exports these helpers' names, which are
used from there (``from psk_verify.pytest_plugin import check_case``). Standard library only
at load, like the plugin.
"""
