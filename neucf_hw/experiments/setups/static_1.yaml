# static_1: the selected target stays at W (27, 35) cm for the whole run (paper Fig. 3,
# Table I: path length ~31 cm from the start W (26, 4)).  Setups differ in the distractor, which has
# the lower expected outcome (value 0.5; default 1), so the selection is NeuCF's to make but biased.
# Positions in the table frame W, cm; times in seconds from the start of the run.
name: static_1
description: Reach a stationary target at (27, 35) cm, alone or with a farther distractor.
time_limit_s: 36
start_cm: [26, 4]
setups:
  - name: A
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [27, 35]}
  - name: B
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [27, 35]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [9, 36], value: 0.5}
  - name: C
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [27, 35]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [44, 37], value: 0.5}
