import sys

from ipcjax.cli import main

sys.exit(main())
