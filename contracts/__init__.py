"""The wire contract: typed, bounded messages that cross a process or network boundary.

Both sides import these schemas (the runtime and the operator CLI; the runtime's HAL and the
plant emulator), so a message is validated against one definition wherever it is received.
Built on msgspec: strict typed decoding of JSON straight into structs, fast enough for the
100 Hz sensor stream, with errors that name the field ("Expected `float`, got `str` - at
`$.values.main_stroke`").
"""
