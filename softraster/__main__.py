import sys

from softraster.cli import main

sys.exit(main())
