# The paper's manual task alignment (section 4.4, Table 3 caption).
#
# The paper's text names one pair: pick-place ~ kettle (4.4). Table 3's body, which held the
# pairs, is missing from the paper; the other pairs are the public prototype's:
#   mw/drawer-close-v3  <-> fk/slide-cabinet                                   (prototype)
#   mw/pick-place-v3    <-> fk/kettle                                          (paper 4.4)
#   mw/door-open-v3     <-> fk/microwave, fk/right-hinge-cabinet, fk/left-hinge-cabinet (prototype)
#   mw/push-v3          <-> fk/light-switch                                    (prototype)
#
# Unique IDs: the Table 3 caption gives them to button-press-topdown, window-close,
# peg-insert-side, reach, drawer-open and to EACH of the four burners. The prototype instead gave
# the four burners one shared ID; to run that reading, copy this file and give the four
# fk/*-burner tasks one common ID. Window-open is in neither of the caption's lists; it has no
# partner in the prototype's pairing either, so it keeps its own ID here.
name: manual
description: "pick-place~kettle (paper 4.4); drawer-close~slide-cabinet, door-open~microwave+both hinge cabinets, push~light-switch (the prototype's pairs; Table 3's body is missing); all other tasks unique (Table 3 caption, each burner included). 14 distinct IDs."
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
  fk/microwave: 3
  fk/right-hinge-cabinet: 3
  fk/left-hinge-cabinet: 3
  fk/light-switch: 1
  fk/top-right-burner: 10
  fk/top-left-burner: 11
  fk/bottom-right-burner: 12
  fk/bottom-left-burner: 13
  fk/slide-cabinet: 5
  fk/kettle: 2
