name: random-4
description: Seeded random one-to-one pairing of Meta-World and Franka Kitchen tasks (salctl alignment
  random --seed 4).
ids:
  mw/reach-v3: 0
  mw/push-v3: 1
  mw/pick-place-v3: 2
  mw/door-open-v3: 3
  mw/drawer-open-v3: 4
  mw/drawer-close-v3: 5
  mw/button-press-topdown-v3: 6
  mw/peg-insert-side-v3: 7
  mw/window-open-v3: 8
  mw/window-close-v3: 9
  fk/microwave: 1
  fk/right-hinge-cabinet: 0
  fk/left-hinge-cabinet: 3
  fk/light-switch: 8
  fk/top-right-burner: 7
  fk/top-left-burner: 9
  fk/bottom-right-burner: 6
  fk/bottom-left-burner: 2
  fk/slide-cabinet: 5
  fk/kettle: 4
