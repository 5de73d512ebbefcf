# @package _global_
# A few-second run of the whole pipeline on the small lake (CI).
defaults:
  - override /env: lake12
tests: 2
schedule:
  periods: [[0, 5], [3, 5], [0, 5]]
