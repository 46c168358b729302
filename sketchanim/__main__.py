from sketchanim.cli import main

raise SystemExit(main())
