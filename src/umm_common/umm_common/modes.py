"""The controller's modes, defined once (the launcher, the experiment and the report import
them). The paper's three curves plus the feed-forward mode this project adds."""

#: in the order of the paper's figures (worst to best)
MODES = ("pid", "acd", "acd_observer", "acd_observer_ff")

#: the inputs each mode needs besides the states and the reference
NEEDS = {"pid": (), "acd": ("P",), "acd_observer": ("P", "D"), "acd_observer_ff": ("P", "D")}

#: modes whose run has observers worth judging (estimate against ground truth, detection)
OBSERVER_MODES = ("acd_observer", "acd_observer_ff")


def degraded_mode(mode: str, have_P: bool, have_D: bool) -> str:
    """The best mode the available inputs allow (acd_observer_ff keeps its feed-forward)."""
    if mode == "acd_observer_ff":
        if have_P and have_D:
            return mode
        return "acd_ff" if have_P else "pid_ff"
    if mode == "acd_observer" and not have_D:
        mode = "acd"
    if mode in ("acd", "acd_observer") and not have_P:     # eq. 23 needs P; D^ alone is not enough
        mode = "pid"
    return mode
