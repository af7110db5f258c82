# rafnn's report over several machines: a matrix of shard jobs, then one job that merges their
# run stores and builds the report, every log reused. Copy to .github/workflows/rafnn-shards.yml.
#
# Each shard job runs `rafnn report --shard K/N`: the runs whose configuration hash is K-1
# modulo N, into its own run store (runs/), uploaded as an artifact. The store is
# content-addressed (runs/<case>/<controller>/<hash16>.mcap, the rate study's results by hash),
# so downloading every shard's artifact into one folder is the merge. The final `rafnn report`
# verifies and reuses every log and draws the page. The same works for `rafnn compare --shard`.
name: rafnn-shards

on:
  workflow_dispatch:
  push:
    branches: [main]

permissions:
  contents: read

env:
  SHARDS: 4 # keep equal to the length of matrix.shard below

jobs:
  shard:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    strategy:
      fail-fast: true
      matrix:
        shard: [1, 2, 3, 4]
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: requirements.lock

      - name: Set up (.venv from requirements.lock, numba's kernels compiled once)
        run: make setup PYTHON=python

      - name: Make this shard's runs
        run: .venv/bin/rafnn report --shard ${{ matrix.shard }}/${{ env.SHARDS }} --runs runs

      - uses: actions/upload-artifact@v4
        with:
          name: runs-shard-${{ matrix.shard }}
          path: runs/
          retention-days: 3

  report:
    needs: shard
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: requirements.lock

      - name: Set up
        run: make setup PYTHON=python

      - name: Merge the shards' run stores (a copy: the store is content-addressed)
        uses: actions/download-artifact@v4
        with:
          pattern: runs-shard-*
          path: runs/
          merge-multiple: true

      - name: The report, every log reused
        run: .venv/bin/rafnn report --runs runs --out report

      - uses: actions/upload-artifact@v4
        with:
          name: report
          path: report/
