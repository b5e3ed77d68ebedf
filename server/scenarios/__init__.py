"""Scenario files (scenarios/*.toml) parsed into typed specs, and the lessons shown
beside them.
"""
