"""The compiled search's data layout: the slots of its parameter and control arrays, its batch rows and what
``improve`` returns. ``fused_model`` fills the parameter arrays; the kernel reads them."""

# what ``improve`` returns
DONE, CHUNK, NEED, GROW, LIMIT = 0, 1, 2, 3, 4
# ctl (int64) slots
C_HEAP, C_INCONS, C_EXPANSIONS, C_RECENT, C_SUCCESSORS, C_LOOKUPS, C_MISSES, C_PARTIAL, C_PLACED, C_DEFERRED, C_UNDEFER = (
    range(11))
CTL_SIZE = 11
# fctl (float64) slots
F_EPS, F_PARTIAL_H = 0, 1
# batch rows
X, Y, YAW, Z, ROLL, PITCH, SUP, UNK, INTR, DX, DY, DYAW, DZ, KEY = range(14)
ROWS = 14
# cost plugin kinds, in the order ``fused_model`` lists them
K_CONST, K_EUCLID, K_CONTACT, K_BOUNDARY = 0, 1, 2, 3
# fp (float64 parameters) slots
(P_CELL, P_BIN, P_MIN_SUP, P_MAX_INTR, P_MAX_UNK, P_MAX_RISK, P_YAW_LO, P_YAW_HI, P_YAW_TOL, P_MAX_DZ, P_MAX_ROLL,
 P_MAX_PITCH, P_RAST_X, P_RAST_Y, P_RAST_RES, P_RTR_SEP, P_RTR_TOL, P_RTR_SHIFT, P_RTR_EPS, P_BODY_X, P_BODY_Y,
 P_BODY_MIN, P_BODY_INV, P_BODY_OX, P_BODY_OY, P_DYN_OX, P_DYN_OY, P_DYN_RES, P_DYN_STEP, P_SWING, P_MARGIN,
 P_MAX_SWING, P_STEP_COST, P_EUC_W, P_EUC_ROT, P_CONTACT_MIN, P_UNKNOWN_RISK, P_B_DZ, P_B_LONG, P_B_YAW_SEP,
 P_B_MIN_SEP, P_B_ROLL, P_B_PITCH, P_B_YAW_REL, P_B_HEIGHT, P_TOL_XY, P_TOL_YAW, P_REACH, P_GUIDE_OX, P_GUIDE_OY,
 P_GUIDE_RES, P_FLOOR_Z, P_FOOT_OX, P_FOOT_OY, P_FOOT_RES, P_BODYG_OX, P_BODYG_OY, P_BODYG_RES, P_DYN_HALF, P_DYN_LEN,
 P_DYN_WID) = range(61)
FP_SIZE = 61
# ip (int64 parameters) slots
(I_BINS, I_IX0, I_IY0, I_W, I_H, I_STORE_DX, I_STORE_DY, I_STORE_W, I_HAS_POLY, I_HAS_RTR, I_BODY, I_HAS_DYN,
 I_DYN_GRID, I_USE_GUIDE, I_USE_HEADING, I_MAX_STEPS, I_MAX_DEPTH, I_START_KEY, I_BODY_REACH, I_PLACE, I_REFINE,
 I_STAMP, I_FLAT, I_FOOT_GRID, I_CENTRE_GRID, I_BODY_GRID, I_FOOT_OUTSIDE, I_COARSE) = range(28)
IP_SIZE = 28
