"""qrlab: neural-network optimal feedback control with built-in closed-loop stability.

Importing the package pins every numeric library's instruction set to AVX2 before any of
them loads (:func:`src.runtime.pin_instruction_sets`): the same seed gives the same bits on
every x86 machine.
"""

from src.runtime import pin_instruction_sets

pin_instruction_sets()
