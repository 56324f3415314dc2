# static_2: two stationary targets; the nearer one (~28 cm from the start) should be selected
# (paper Table I: path length ~28 cm). The farther one has the lower expected outcome (value 0.5).
name: static_2
description: Choose between two stationary targets; the nearer one is expected.
time_limit_s: 36
start_cm: [26, 4]
setups:
  - name: A
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [38, 30]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [12, 38], value: 0.5}
  - name: B
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [15, 30]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [40, 38], value: 0.5}
  - name: C
    expected: {reach: 1}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [30, 32]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [8, 36], value: 0.5}
