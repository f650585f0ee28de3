"""04 -- Run one layout of the thesis in simulation (Section 4.3, Layout 1).

:func:`gptally.sim.simulate` runs the whole system -- the orchestrator's fast loop (SI,
speed scale, ISO/TS 15066 floor, QP filter) and its slow language loop (routing, GPT_f,
the stop/decide cycle) -- on a simulated UR5e stacking cubes beside a scripted person
(Alg. 3/4). The user's words set GPT_f through the offline interpreter; no model, no
network. The same run for another GPT_f changes the completion time and the stops, the
measures of Tables 5.2-5.4. Run: ``python examples/04_run_one_layout.py [LAYOUT]``.
"""

from __future__ import annotations

import sys

from gptally.sim import simulate

layout = int(sys.argv[1]) if len(sys.argv) > 1 else 1
said = "I feel normal around robots"
result = simulate(layout, say=said)

print(f"Layout {result.layout}, the user said {said!r}: GPT_f = {result.gpt_factor:.2f}")
print(f"  completed: {result.completed} ({result.cubes} cubes) in {result.time_s:.1f} s")
print(f"  mean TCP speed {result.avg_speed:.3f} m/s, mean SI {result.mean_si:.2f}")
print(f"  closest approach {result.min_distance:.2f} m, {result.stops} stop(s)")
print(
    f"  decisions {result.decisions}, withdrawals {result.withdrawals}, "
    f"changes of objective {result.objective_changes}"
)
print(f"  the ISO/TS 15066 floor set the speed for {result.floor_limited_s:.2f} s")
for event in result.events.of_kind("decision")[:3]:
    data = event.data
    print(f"  t={event.time:5.2f} s stopped: {data.get('decision')} ({data.get('basis')})")
