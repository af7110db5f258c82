# rafnn in GitHub Actions: the regression gate, then the report, both kept as artifacts.
# Copy to .github/workflows/rafnn.yml. The gate needs a committed baseline, made once with
#   .venv/bin/rafnn compare --save-baseline baselines/paper.json
# (re-make it, in a reviewed commit, when a change of numbers is intended).
name: rafnn

on:
  push:
    branches: [main]
  pull_request:

permissions:
  contents: read

jobs:
  reproduce:
    runs-on: ubuntu-latest
    timeout-minutes: 20
    env:
      BASELINE: baselines/paper.json
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: requirements.lock

      - name: Set up (.venv from requirements.lock)
        run: make setup PYTHON=python

      - name: Lint (ruff, import layers, types)
        run: make lint

      - name: Regression gate (rafnn compare --baseline)
        id: gate
        run: |
          set -o pipefail
          # metrics robust to floating-point rounding (docs/metrics.md, "The CI gate")
          .venv/bin/rafnn compare --runs runs --baseline "$BASELINE" --tolerance 5% --format markdown \
            --metric window.rms_error --metric window.rms_error_joints --metric window.max_error \
            --metric convergence_time --metric window.rms_torque --metric window.peak_torque \
            --metric window.torque_total_variation | tee compare.md

      - name: Metrics table into the job summary
        if: always()
        run: |
          {
            echo "## rafnn compare"
            if [ -s compare.md ]; then cat compare.md; else echo "compare produced no table (see the gate step)"; fi
          } >> "$GITHUB_STEP_SUMMARY"

      - name: Report (reuses the gate's logs)
        if: always()
        run: .venv/bin/rafnn report --runs runs --out report

      - name: Upload the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: report
          path: report/
          if-no-files-found: warn

      - name: Upload the run logs
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: runs
          path: runs/
          if-no-files-found: warn
          retention-days: 14
