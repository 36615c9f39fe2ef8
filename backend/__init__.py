"""The Flapscope platform: REST API, database, storage and the services behind them.

Imports :mod:`flapscope` (the science library); the library never imports this package.
"""
