"""tdcr_mdn.evaluation"""
