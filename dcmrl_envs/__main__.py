from dcmrl_envs.cli import main
import sys
sys.exit(main())
