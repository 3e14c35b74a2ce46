# Every task gets its own one-hot ID: no alignment across domains (20 distinct IDs).
name: unique
description: Every task of both domains has its own ID (20 distinct IDs); nothing is aligned.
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
  fk/microwave: 10
  fk/right-hinge-cabinet: 11
  fk/left-hinge-cabinet: 12
  fk/light-switch: 13
  fk/top-right-burner: 14
  fk/top-left-burner: 15
  fk/bottom-right-burner: 16
  fk/bottom-left-burner: 17
  fk/slide-cabinet: 18
  fk/kettle: 19
