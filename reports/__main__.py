from reports.build import main

main()
