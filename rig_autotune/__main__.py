from rig_autotune.cli import main

main()
