# The paper's published values: Tables 4 and 5 (appendix H), millions of network updates for a
# task to first reach 90% success, 0 where the procedure never learned it. Rows in the paper's
# order, with the paper's task name and the salctl task key it stands for. Table 1's body is
# missing from the paper's text (only its caption survives); its procedures and tasks are those
# of Tables 4 and 5, so `salctl study report table1` shows these values.
#
# Hinge cabinets: only the crossed reading fits (docs/protocol.md, "What is the paper's and
# what is ours"): the paper's "Top Left Hinge Cabinet" (learned, 125.9 single) is our
# fk/right-hinge-cabinet, which the arm can reach; its "Top Right Hinge Cabinet" (0 everywhere)
# is our fk/left-hinge-cabinet, whose handle is out of the arm's reach.
#
# tests/test_studies.py checks every value against the paper's text.
columns:
  single: "Single domain"
  50-50: "FK&MW(50/50)"
  high-fk: "High FK"
  high-mw: "High MW"
tables:
  table4:
    title: "Table 4: Millions of network updates for each training procedure on Meta-World tasks"
    domain: mw
    rows:
      - {paper: "Door Open", task: mw/door-open-v3, single: 32.0, 50-50: 168.5, high-fk: 46.9, high-mw: 69.1}
      - {paper: "Drawer Close", task: mw/drawer-close-v3, single: 6.4, 50-50: 10.7, high-fk: 2.4, high-mw: 11.5}
      - {paper: "Drawer Open", task: mw/drawer-open-v3, single: 42.7, 50-50: 211.2, high-fk: 24.8, high-mw: 53.9}
      - {paper: "Window Open", task: mw/window-open-v3, single: 25.6, 50-50: 185.6, high-fk: 46.9, high-mw: 72.7}
      - {paper: "Window Close", task: mw/window-close-v3, single: 14.9, 50-50: 155.7, high-fk: 43.7, high-mw: 64.8}
      - {paper: "Peg Insert Side", task: mw/peg-insert-side-v3, single: 0.0, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Pick Place", task: mw/pick-place-v3, single: 0.0, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Push", task: mw/push-v3, single: 0.0, 50-50: 0.0, high-fk: 0.0, high-mw: 140.8}
      - {paper: "Button Press Topdown", task: mw/button-press-topdown-v3, single: 49.1, 50-50: 215.5, high-fk: 91.7, high-mw: 110.9}
      - {paper: "Reach", task: mw/reach-v3, single: 17.1, 50-50: 19.2, high-fk: 12.7, high-mw: 27.9}
    total: {single: 187.7, 50-50: 966.4, high-fk: 269.1, high-mw: 551.7}
  table5:
    title: "Table 5: Millions of network updates for each training procedure on Franka Kitchen tasks"
    domain: fk
    rows:
      - {paper: "Slide Cabinet", task: fk/slide-cabinet, single: 14.9, 50-50: 19.2, high-fk: 11.5, high-mw: 4.3}
      - {paper: "Microwave", task: fk/microwave, single: 76.8, 50-50: 147.2, high-fk: 38.3, high-mw: 71.5}
      - {paper: "Top Right Hinge Cabinet", task: fk/left-hinge-cabinet, single: 0.0, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Top Left Hinge Cabinet", task: fk/right-hinge-cabinet, single: 125.9, 50-50: 243.2, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Top Right Burner", task: fk/top-right-burner, single: 19.2, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Top Left Burner", task: fk/top-left-burner, single: 185.6, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Bottom Right Burner", task: fk/bottom-right-burner, single: 6.4, 50-50: 0.0, high-fk: 0.0, high-mw: 68.4}
      - {paper: "Bottom Left Burner", task: fk/bottom-left-burner, single: 138.7, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Kettle", task: fk/kettle, single: 0.0, 50-50: 0.0, high-fk: 0.0, high-mw: 0.0}
      - {paper: "Light Switch", task: fk/light-switch, single: 14.9, 50-50: 125.9, high-fk: 110.1, high-mw: 41.2}
    total: {single: 582.4, 50-50: 535.5, high-fk: 159.9, high-mw: 185.4}
