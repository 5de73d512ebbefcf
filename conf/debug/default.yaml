# @package _global_
# Quick look: the small lake, one test, a short schedule.
defaults:
  - override /env: lake12
tests: 1
schedule:
  periods: [[0, 3], [2, 3]]
