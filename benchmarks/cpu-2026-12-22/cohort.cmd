/work/wt-docs/.venv/bin/python -m exojax cohort --config experiments/cohort.toml --out /work/wt-docs/runs/cohort
