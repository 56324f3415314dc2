# switch_2: two targets; the one the controller selects is removed 3 s after movement onset, so the arm must
# switch to the other (paper Fig. 5: top-right target removed, top-left one reached; in W
# "right" is small x, "top" is large y).
name: switch_2
description: Two targets; the selected (nearer) one is removed mid-reach.
time_limit_s: 36
start_cm: [26, 4]
setups:
  - name: A
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [14, 34]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [40, 38]}
      - {t: 8.0, action: remove, id: selected}
  - name: B
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [24, 30]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [8, 36]}
      - {t: 8.0, action: remove, id: selected}
  - name: C
    expected: {reach: 2}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [36, 28]}
      - {t: 0, action: place, id: 2, kind: target, position_cm: [16, 38]}
      - {t: 8.0, action: remove, id: selected}
