python -m exojax.experiments.parity --steps 1000
