"""explore shows what the workers' Verilator builds are doing and for how long."""

import re

from sim.experiments.explore import _BuildStatus


def test_explore_shows_the_workers_builds():
    class Bar:
        postfix = None

        def set_postfix_str(self, s):
            self.postfix = s

    st = _BuildStatus(None, Bar())
    assert st.text() == ""
    st._event((0, {"worker": "w1", "what": "Vtop", "stage": "C++ compile", "elapsed": 37.0, "done": False}))
    st._event((0, {"worker": "w2", "what": "Vtop", "stage": "verilating", "elapsed": 2.0, "done": False}))
    assert re.fullmatch(r"verilator: building Vtop \(C\+\+ compile\) 3[78] s, 1 more build\(s\)", st.text())
    st._event((0, {"worker": "w1", "what": "Vtop", "stage": "installing", "elapsed": 40.0, "done": True}))
    assert st.text().startswith("verilator: building Vtop (verilating)")
