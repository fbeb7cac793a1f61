"""``python -m eval.bench {sim,env,train,update,design}``: see ``eval.bench.cli``."""

import sys

from eval.bench.cli import main

sys.exit(main())
