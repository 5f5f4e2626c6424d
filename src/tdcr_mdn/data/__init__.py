"""tdcr_mdn.data"""
