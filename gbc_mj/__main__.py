from gbc_mj.cli import main

raise SystemExit(main())
