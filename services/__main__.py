from fsnet.services.cli import main

main()
