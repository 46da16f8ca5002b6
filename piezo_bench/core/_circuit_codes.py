"""The integer codes the circuits' kernel and its Python side share (no numba: `circuits` and
the compiled kernels read them alike). See `_kernels`' interface-circuits section."""

__all__ = [
    'ACTION_BROWNOUT',
    'ACTION_BURST',
    'ACTION_DUMP',
    'ACTION_DUMP_CONDUCTING_NEG',
    'ACTION_DUMP_CONDUCTING_POS',
    'ACTION_NONE',
    'ACTION_TRANSFER',
    'CC_BATTERY',
    'CC_BURST_J',
    'CC_EFFICIENCY',
    'CC_INDUCTANCE',
    'CC_KIND',
    'CC_MIN_SWING',
    'CC_STORAGE_F',
    'CC_SUPPLY',
    'KIND_BRIDGE',
    'KIND_SECE',
    'KIND_SSHI_PARALLEL',
    'KIND_SSHI_SERIES',
    'PIECE_BITS',
    'PIECE_MULTIPLES',
]

ACTION_NONE = -1
ACTION_TRANSFER = -2
ACTION_BURST = -3
ACTION_DUMP = -4  # a lossless discharge to v_p = 0 (SSHI with gamma = 0): the switch takes 1/2 L i^2
# the parallel SSHI's ring ends with the bridge conducting beside it: as ACTION_DUMP, then the
# bridge goes on conducting (mode 1 / 2) instead of blocking (mode 0)
ACTION_DUMP_CONDUCTING_POS = -5
ACTION_DUMP_CONDUCTING_NEG = -6
# the sensor node's storage is empty: it browns out and draws nothing until it wakes again
ACTION_BROWNOUT = -7
#: ``circuit_constants`` layout (float64 array handed to the kernel).
#: ``CC_SUPPLY``: the index of the sensor node's supply state (1 running, 0 browned out), -1 none.
CC_INDUCTANCE, CC_EFFICIENCY, CC_STORAGE_F, CC_BURST_J, CC_BATTERY, CC_MIN_SWING, CC_KIND, CC_SUPPLY = range(8)
#: ``CC_KIND`` values: how a switching instant starts a ring.
KIND_BRIDGE, KIND_SSHI_PARALLEL, KIND_SSHI_SERIES, KIND_SECE = range(4)
#: A circuit's energy forms are tabled by *piece*: ``k`` consecutive blocks of ``2^(PIECE_BITS g)``
#: ticks (the finest block), ``k = 1..PIECE_MULTIPLES``, at index ``g PIECE_MULTIPLES + k - 1``.
#: A walk takes aligned binary blocks (growing to the grid from an unaligned start, halving
#: into an event); consecutive blocks within one base-16 digit, up to 15 of its units, share
#: one piece, so an event's walk flushes a few forms, not one for each block.
PIECE_BITS = 4
PIECE_MULTIPLES = (1 << PIECE_BITS) - 1
