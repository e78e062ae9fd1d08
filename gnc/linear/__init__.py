"""Linear models of the attitude loops: operating points, loops, margins.

``python -m gnc.linear_analysis`` is the command-line front end (see its docstring for the
loop model).
"""
