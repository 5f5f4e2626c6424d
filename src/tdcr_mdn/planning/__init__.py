"""tdcr_mdn.planning"""
