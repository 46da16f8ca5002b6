"""Tests of your own node against the bench, with the ``bench`` fixture that piezo_bench installs.

    python -m pytest examples/test_with_bench.py

Each test gets the bench in a private ROS domain; whatever it starts is stopped at its end.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

MY_HARVESTER = [sys.executable, str(Path(__file__).with_name('my_harvester.py'))]


def test_my_harvester_harvests_what_the_built_in_resistor_does(bench) -> None:  # type: ignore[no-untyped-def]
    mine = bench.run('road', duration_s=2.0, external={'harvester': MY_HARVESTER})
    built_in = bench.run('road', duration_s=2.0)
    assert mine['ideal'] == built_in['ideal']  # bit for bit
    assert mine['measured'] == built_in['measured']


def test_my_harvester_announces_its_port_law(bench) -> None:  # type: ignore[no-untyped-def]
    run = bench.run('utm', duration_s=1.0, load_kohm=97.78, external={'harvester': MY_HARVESTER}, wait=False)
    law = bench.wait_for('/load/law')  # plain rclpy, in the bench's domain, while the run goes
    assert json.loads(law.data) == {'circuit': 'resistive', 'resistance_ohm': 97780.0}
    assert run.report()['ideal']['P_ele_W'] > 0.0
