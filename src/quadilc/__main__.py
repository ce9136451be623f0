from quadilc.cli import main

raise SystemExit(main())
