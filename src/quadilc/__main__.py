from quadilc.cli import console

raise SystemExit(console())
