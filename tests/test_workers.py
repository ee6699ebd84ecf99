"""Independent jobs on two processes give what they give in one."""

import os
import time

import pytest
import torch

from lunarlab import workers
from lunarlab.workers import parallel_map


def _train(seed: int) -> torch.Tensor:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(8, 32), torch.nn.ReLU(), torch.nn.Linear(32, 4))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x, y = torch.randn(256, 8), torch.randint(0, 4, (256,))
    for _ in range(30):
        opt.zero_grad()
        torch.nn.functional.cross_entropy(net(x), y).backward()
        opt.step()
    return torch.cat([p.detach().flatten() for p in net.parameters()])


def test_results_in_order_and_closures_allowed():
    offset = 10
    assert parallel_map(lambda x: x * x + offset, range(7), workers=2) == [x * x + offset for x in range(7)]
    assert parallel_map(lambda x: x, [], workers=2) == []


def test_a_seeded_training_gives_the_same_bits_in_a_worker():
    alone = [_train(s) for s in (0, 1, 2)]
    for a, b in zip(alone, parallel_map(_train, (0, 1, 2), workers=2)):
        assert torch.equal(a, b)


def test_workers_draw_no_progress_bars_and_errors_reach_the_caller():
    assert parallel_map(lambda _: os.environ.get("LUNARLAB_PROGRESS"), [0, 1], workers=2) == ["0", "0"]

    def boom(x):
        raise ValueError(f"bad job {x}")
    with pytest.raises(ValueError, match="bad job"):
        parallel_map(boom, [1, 2], workers=2)


def test_where_workers_cannot_be_forked_the_jobs_run_here(monkeypatch):
    monkeypatch.delenv("LUNARLAB_WORKERS", raising=False)
    for platform in ("darwin", "win32"):
        monkeypatch.setattr(workers.sys, "platform", platform)
        assert not workers.can_fork()
        assert workers.default_workers() == 1
        # even when asked for two: the same results, from this process
        assert parallel_map(lambda _: os.getpid(), [0, 1, 2], workers=2) == [os.getpid()] * 3
    monkeypatch.setattr(workers.sys, "platform", "linux")
    assert workers.default_workers() in (1, 2)
    assert os.getpid() not in parallel_map(lambda _: os.getpid(), [0, 1], workers=2)


def test_the_workers_setting_is_checked(monkeypatch):
    monkeypatch.setenv("LUNARLAB_WORKERS", "3")
    assert workers.default_workers() == 3
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv("LUNARLAB_WORKERS", bad)
        with pytest.raises(ValueError, match="LUNARLAB_WORKERS must be a positive integer"):
            workers.default_workers()


@pytest.mark.skipif(not workers.can_fork(), reason="workers are forked only on Linux")
def test_cpu_seconds_count_the_workers_time_and_not_the_waiting():
    def burn(_):
        start = time.process_time()
        while time.process_time() - start < 0.3:
            pass
        return time.process_time() - start

    before = workers.cpu_seconds()
    used = parallel_map(burn, range(2), workers=2)
    assert workers.cpu_seconds() - before >= 0.9 * sum(used)     # the parent itself only waited
    before = workers.cpu_seconds()
    time.sleep(0.3)
    assert workers.cpu_seconds() - before < 0.1
