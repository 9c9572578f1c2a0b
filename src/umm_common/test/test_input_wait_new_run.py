from umm_common.timing import InputWait


def test_new_run_with_an_older_time_base_drops_the_old_runs_inputs():
    """StampPolicy's resync: a new time base *behind* the old one (clock stepped back) is a new
    run; reset(keep_from=its first stamp) must drop the old run's inputs (their stamps are larger,
    so the new run's would never replace them) and the new run's first state is answered with
    its own P. (The reviewer's case: it failed before the fix.)"""
    answered = []
    w = InputWait(("P",), 0.0003, lambda s, p: answered.append((s, w.get("P"))), lambda: None, lambda: None)
    for k in range(5):
        s = 10_000_000_000 + k * 1_000_000
        w.input("P", s, f"old{k}")
        w.state(s, None)
    new0 = 5_000_000_000
    w.reset(keep_from=new0)
    w.input("P", new0, "new0")
    w.state(new0, None)
    assert answered[-1][1] == (new0, "new0"), answered[-1]
