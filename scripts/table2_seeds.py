"""scripts/table2.sh at paper scale: demos per operation -> seeds per column.

A seed gives one demo per transition, so a column of N demos per operation
takes ceil(N / (transitions per operation)) seeds.

Usage: python3 table2_seeds.py PLAN_JSON "200 500 1000"
"""

import json
import math
import sys

plan = json.loads(sys.argv[1])
per = plan["transitions"] / plan["operations"]
print(" ".join(str(math.ceil(int(n) / per)) for n in sys.argv[2].split()))
