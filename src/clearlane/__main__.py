from clearlane.cli import main

main()
