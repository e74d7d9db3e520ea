"""The dispatch rate of a `coordinator bench-dispatch --json` line on stdin
(scripts/bench-binaries.sh, scripts/bench-tls.sh)."""

import json
import sys

print(json.load(sys.stdin)["jobs_per_second"])
