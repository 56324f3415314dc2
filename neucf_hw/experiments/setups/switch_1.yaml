# switch_1: one target; during the reach it is removed and a new target is placed elsewhere
# at the same instant.  The camera tracker reports the removal 3 s later ("disappeared").
name: switch_1
description: The only target is taken away mid-reach and a new one is placed.
time_limit_s: 36
start_cm: [26, 4]
setups:
  - name: A
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [27, 35]}
      - {t: 8.0, action: remove, id: 1}
      - {t: 8.0, action: place, id: 2, kind: target, position_cm: [12, 30]}
  - name: B
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [16, 32]}
      - {t: 8.0, action: remove, id: 1}
      - {t: 8.0, action: place, id: 2, kind: target, position_cm: [40, 34]}
  - name: C
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [38, 30]}
      - {t: 8.0, action: remove, id: 1}
      - {t: 8.0, action: place, id: 2, kind: target, position_cm: [20, 38]}
