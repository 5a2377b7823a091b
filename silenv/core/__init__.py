"""The foundation every layer may use: errors, value checks, limits, threads, the data folder, the version.

Imports nothing else of silenv.
"""
