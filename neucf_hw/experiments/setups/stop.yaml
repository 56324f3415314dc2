# stop: a green stop beacon appears mid-reach; the arm should come to rest before the target
# (paper Table II: ~16 cm travelled of a ~30 cm reach). The cue rule is the same for every
# controller: the stop beacon appears when the hand has covered half of the start-to-target distance.
name: stop
description: Interrupt a reach by placing a stop beacon when the hand is half way to the target.
time_limit_s: 36
start_cm: [26, 4]
setups:
  - name: A
    expected: {stop: true}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [27, 35]}
      - {t: 0, after: half_way, action: place, id: 2, kind: stop, position_cm: [10, 20]}
  - name: B
    expected: {stop: true}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [15, 32]}
      - {t: 0, after: half_way, action: place, id: 2, kind: stop, position_cm: [40, 22]}
  - name: C
    expected: {stop: true}
    events:
      - {t: 0, action: place, id: 1, kind: target, position_cm: [38, 34]}
      - {t: 0, after: half_way, action: place, id: 2, kind: stop, position_cm: [12, 22]}
