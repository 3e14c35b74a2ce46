# A manual task alignment over three domains: Meta-World, the Franka Kitchen and Fetch.
#
# The Meta-World ~ kitchen pairs are those of salctl's `manual` alignment (alignments/manual.yaml:
# the paper's pick-place ~ kettle, section 4.4, and the prototype's other pairs). Each Fetch task
# joins the Meta-World task that asks the same motion of the end effector, and so that task's
# kitchen partner where it has one:
#   fetch/reach          ~ mw/reach-v3                       move the gripper to a point in space
#   fetch/push           ~ mw/push-v3 ~ fk/light-switch       push an object along the table (the
#                                                             switch is pushed sideways by the hand)
#   fetch/pick-and-place ~ mw/pick-place-v3 ~ fk/kettle       grasp, lift, carry, set down
#   fetch/slide          ~ its own ID: one strike that lets go of the object, which no task of
#                          the other domains asks for
# Meta-World's reach has no kitchen partner (the kitchen has no free-space reaching task), so the
# reach pair spans two domains only.
name: manual-fetch
description: "manual (mw~fk) with fetch/reach~mw/reach, fetch/push~mw/push~fk/light-switch, fetch/pick-and-place~mw/pick-place~fk/kettle; fetch/slide unique. 15 distinct IDs."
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
  fetch/reach: 0
  fetch/push: 1
  fetch/pick-and-place: 2
  fetch/slide: 14
