"""Any command-line reconstruction method behind the plantbench Method protocol (registered as
``external``): configs with train and render commands, run as argument lists, never through a shell."""
