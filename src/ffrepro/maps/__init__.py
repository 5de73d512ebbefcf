"""Shipped lake maps (package data): ``lake100.txt`` (default), ``lake12.txt`` (tests, smoke)."""
