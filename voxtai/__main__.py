import sys

from voxtai.cli import main

sys.exit(main())
