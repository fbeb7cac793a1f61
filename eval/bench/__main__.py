"""``python -m eval.bench {sim,env,train,update,design}``: see ``eval.bench.throughput``."""

import sys

from eval.bench.throughput import main

sys.exit(main())
