"""One finished cell of scripts/table2.sh (a method at a column) as a JSON
line: its seeds, method, and the build's, training's and evaluation's JSON.

Usage: python3 table2_cell.py SEEDS MODE BUILD_JSON TRAIN_JSON EVAL_JSON
"""

import json
import sys

seeds, mode, build, train, evaluation = sys.argv[1:]
print(json.dumps({"seeds": int(seeds), "mode": mode, "build": json.loads(build),
                  "train": json.loads(train), "eval": json.loads(evaluation)}))
