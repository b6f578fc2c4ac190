"""The one vocabulary of vreelab: limb names and order, stream names, ports, flags and track states.

Every other module imports these; none retypes them. The limb order is the tracker IDs' and the
position ports' order (thesis 5.2.1: left hand 2005, left foot 2006).
"""

LIMBS = ("left_hand", "left_foot", "right_hand", "right_foot")
