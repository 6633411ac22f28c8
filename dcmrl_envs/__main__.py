import sys

from dcmrl_envs.cli import main

sys.exit(main())
