from intentnav.cli import main

raise SystemExit(main())
