"""A short soak (docs/reliability.md; ``bench/soak.py`` is the long one): 100 steps on emulators that
lose 3 % of the servos' status packets and delay 3 % of the rosbridge messages by 0.3 s. Every loss is
retried or waited for and counted, and nothing stops the robot."""

from __future__ import annotations

import pytest

from gazefg.hw.emulators.soak import soak

pytestmark = pytest.mark.timeout(180)


@pytest.mark.slow
def test_a_lossy_soak_ends_at_its_step_limit_with_the_losses_counted(tmp_path):
    result = soak(steps=100, dt=0.2, servo_loss=0.03, delay_prob=0.03, delay_s=0.3, seed=3, folder=tmp_path)
    said = "; ".join(f"{k}={v}" for k, v in result.items())  # every failure below shows all of it
    assert (result["status"], result["code"]) == ("step limit (100) reached", 0), said
    assert result["steps"] == 100, said
    assert result["servo_lost"] > 0 and result["messages_delayed"] > 0, f"no fault was injected: {said}"
    # every answer lost while the robot stepped was asked for again (a busy machine adds some of its own:
    # late answers); those lost at the shutdown's torque-off are after the last step's count
    assert result["bus_retries"] >= result["servo_lost_stepping"] > 0, f"fewer retries than lost answers: {said}"
    spurious = [f for f in result["faults"] if "odometry gap" in f or "stopped answering" in f]
    assert not spurious, f"a transient loss was taken for a fault: {spurious}; {said}"
    # the base never stopped for want of a command: with a 0.1 s repeat and 0.3 s delays, commands
    # reach it at most ~0.4 s apart, within its 0.5 s command timeout
    assert result["base_timeouts"] == 0, (f"the base stopped on its command timeout {result['base_timeouts']}× "
                                          f"(longest gap between commands {result['longest_command_gap_s']:.2f} s); "
                                          f"{said}")
