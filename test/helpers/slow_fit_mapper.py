"""``radiation_mapper`` whose every fit first holds for ``SLOW_FIT_S`` wall seconds (default 6):
a long fit on a loaded machine. Prints ``slow fit begins`` / ``slow fit ends`` (flushed), then
runs the real fit. usage: python slow_fit_mapper.py --ros-args ..."""

from __future__ import annotations

import os
import sys
import time

from gamma_loc.mapping import estimate

HOLD_S = float(os.environ.get("SLOW_FIT_S", "6"))
_real_fit = estimate.SourceFitter.fit


def _slow_fit(self, data, seeds, isotope):
    print(f"slow fit begins: {data.n} cones", flush=True)
    time.sleep(HOLD_S)  # the node's callbacks must go on meanwhile
    result = _real_fit(self, data, seeds, isotope)
    print("slow fit ends", flush=True)
    return result


estimate.SourceFitter.fit = _slow_fit

if __name__ == "__main__":
    from gamma_loc.nodes.radiation_mapper import main

    sys.exit(main(sys.argv))
