"""Forked work is offered only where a fork can have children."""

import multiprocessing

from quadilc._processes import can_fork


def _in_daemon(answers):
    answers.put(can_fork())


def test_a_daemonic_process_is_told_it_cannot_fork():
    if "fork" not in multiprocessing.get_all_start_methods():
        assert not can_fork()
        return
    assert can_fork()
    ctx = multiprocessing.get_context("fork")
    answers = ctx.SimpleQueue()
    p = ctx.Process(target=_in_daemon, args=(answers,), daemon=True)
    p.start()
    p.join(30)
    assert answers.get() is False  # a daemonic process may not start children
