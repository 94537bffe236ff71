from hgtool.cli import main

main()
