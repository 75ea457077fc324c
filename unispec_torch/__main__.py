import sys

from unispec_torch.cli import main

sys.exit(main())
