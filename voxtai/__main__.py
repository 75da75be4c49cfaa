from voxtai.cli import main

main()
