# A small NeuCF sweep (README, "Parameter sweeps on Ray"): one scenario, one setup, one seed, the
# action initiation threshold at two values. `neucf sweep examples/sweep_small.yaml --out out/sweep`
scenarios: [static_1]
setups: [A]
seeds: 1
controllers: [neucf]
grid:
  initiation_threshold: [0.85, 0.9]
metrics: [error_norm_cm, path_length_cm, operating_time_s]
